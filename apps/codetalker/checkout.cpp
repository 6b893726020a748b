#include "checkout.h"

#include "codetalker/io/error.h"

#include <unistd.h>

namespace fs = std::filesystem;

namespace codetalker::cli {

namespace {
constexpr const char* kInstalledData = "share/codetalker";
}  // namespace

fs::path checkout_root_with(const std::string& relative) {
  if (fs::exists(relative)) return fs::current_path();
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n > 0) {
    buf[n] = 0;
    for (fs::path p = fs::path(buf).parent_path(); !p.empty() && p != p.root_path(); p = p.parent_path()) {
      if (fs::exists(p / relative)) return p;
      // An installed tree (cmake --install): PREFIX/bin/codetalker, the data in PREFIX/share/codetalker.
      if (fs::exists(p / kInstalledData / relative)) return p / kInstalledData;
    }
  }
  return {};
}

BundledModel bundled_model() {
  const fs::path root = checkout_root_with("models/synth_stage2.pth.tar");
  if (root.empty())
    throw Error("bundled model not found (models/synth_stage2.pth.tar): run from the codetalker checkout, or install it (cmake --install build --prefix P)");
  return {(root / "config/synth/stage2.yaml").string(), (root / "models/synth_stage2.pth.tar").string(),
          (root / "models/synth_stage1.pth.tar").string(), (root / "config/synth/wav2vec2").string(),
          (root / "models/synth_face.ply").string()};
}

}  // namespace codetalker::cli
