// The path rule of config.h: which keys hold paths and what a relative one is relative to.
#include <filesystem>
#include <set>

#include "codetalker/io/config.h"
#include "codetalker/io/error.h"

namespace fs = std::filesystem;

namespace codetalker::io {

bool Config::is_path_key(const std::string& key) {
  static const std::set<std::string> keys = {
      "data_root",  "laplacian_mesh", "vqvae_pretrained_path", "wav2vec2model_path", "model_path",
      "weight",     "resume",         "save_path",             "save_folder",        "demo_wav_path",
      "demo_output_path", "demo_npy_save_folder"};
  return keys.count(key) != 0;
}

std::string Config::path_base(const std::string& file) {
  const fs::path dir = fs::absolute(file).lexically_normal().parent_path();
  // The released layout: <root>/config/<dataset>/<file>.yaml, paths relative to <root>.
  if (dir.parent_path().filename() == "config") return dir.parent_path().parent_path().string();
  return dir.string();
}

void Config::resolve_path(const std::string& key, Entry& e, const std::string& base) {
  if (!is_path_key(key) || e.value.type != ConfigType::String || e.value.s.empty()) return;
  if (key == "resume" && e.value.s == "auto") return;  // a word (common.h), not a file
  const fs::path p(e.value.s);
  if (p.is_absolute()) return;
  // Keep a trailing separator (the released `data_root: ./vocaset/`, `demo/output/`).
  const bool folder = e.value.s.back() == '/';
  std::string abs = ((base.empty() ? fs::current_path() : fs::path(base)) / p).lexically_normal().string();
  if (folder && abs.back() != '/') abs += '/';
  if (!folder && abs.size() > 1 && abs.back() == '/') abs.pop_back();
  e.written = e.value;
  e.value.s = abs;
}

const ConfigValue& Config::as_written(const std::string& key) const {
  const Entry& e = entry(key);
  return e.written ? *e.written : e.value;
}

void Config::rebase_paths(const std::string& from, const std::string& to) {
  const fs::path a = fs::absolute(from).lexically_normal(), b = fs::absolute(to).lexically_normal();
  auto strip = [](fs::path p) { return p.filename().empty() ? p.parent_path() : p; };
  const fs::path src = strip(a), dst = strip(b);
  for (auto& kv : entries_) {
    Entry& e = kv.second;
    if (!is_path_key(kv.first) || e.value.type != ConfigType::String || e.value.s.empty()) continue;
    if (kv.first == "resume" && e.value.s == "auto") continue;
    const fs::path p = fs::absolute(e.value.s).lexically_normal();
    const fs::path rel = strip(p).lexically_relative(src);
    if (rel.empty() || *rel.begin() == "..") continue;  // not inside `from`
    const bool folder = e.value.s.back() == '/';
    std::string moved = (rel == "." ? dst : dst / rel).lexically_normal().string();
    if (folder && moved.back() != '/') moved += '/';
    e.value.s = moved;
  }
}

}  // namespace codetalker::io
