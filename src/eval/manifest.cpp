#include "codetalker/eval/manifest.h"

#include <filesystem>
#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace fs = std::filesystem;

namespace codetalker::eval {

namespace {
constexpr const char* kFormat = "codetalker-test-1";
}  // namespace

void write_test_manifest(const std::string& save_folder, const TestManifest& m) {
  nlohmann::json seqs = nlohmann::json::array();
  for (const auto& s : m.sequences) seqs.push_back({{"stem", s.stem}, {"conditions", s.conditions}});
  const nlohmann::json j = {{"format", kFormat},       {"stage", m.stage},
                            {"dataset", dataset_name(m.dataset)}, {"gt_stride", m.gt_stride}, {"frame_window", m.frame_window},
                            {"ground_truth", m.gt_dir}, {"templates", m.templates},
                            {"sequences", seqs}};
  const std::string text = j.dump(1) + "\n";
  io::write_file_atomic((fs::path(save_folder) / kTestManifestFile).string(), text.data(), text.size());
}

std::optional<TestManifest> find_test_manifest(const std::string& folder, std::string* path) {
  fs::path p = fs::path(folder) / kTestManifestFile;
  if (!fs::exists(p)) {
    fs::path dir = fs::path(folder).lexically_normal();
    if (dir.filename().empty()) dir = dir.parent_path();
    if (dir.filename() != "npy") return std::nullopt;
    p = dir.parent_path() / kTestManifestFile;
    if (!fs::exists(p)) return std::nullopt;
  }
  const std::string file = p.string();
  if (path) *path = file;
  TestManifest m;
  try {
    const auto bytes = io::read_file(file, 64 << 20);
    const auto j = nlohmann::json::parse(bytes.begin(), bytes.end());
    if (j.value("format", "") != kFormat) throw FormatError(file, "not a codetalker test record (format)");
    m.stage = j.at("stage").get<int>();
    if (m.stage != 1 && m.stage != 2) throw FormatError(file, "stage must be 1 or 2");
    m.dataset = parse_dataset(j.at("dataset").get<std::string>());
    if (m.dataset == Dataset::Auto) throw FormatError(file, "no dataset");
    m.gt_stride = j.at("gt_stride").get<int64_t>();
    if (m.gt_stride < 1 || m.gt_stride > 16) throw FormatError(file, "gt_stride out of range");
    m.frame_window = j.value("frame_window", int64_t(1));
    if (m.frame_window < 1 || m.frame_window > 256) throw FormatError(file, "frame_window out of range");
    m.gt_dir = j.at("ground_truth").get<std::string>();
    m.templates = j.at("templates").get<std::string>();
    for (const auto& s : j.at("sequences")) {
      TestManifest::Sequence q;
      q.stem = s.at("stem").get<std::string>();
      q.conditions = s.at("conditions").get<std::vector<std::string>>();
      // Names become file names: no folders, nothing outside the save folder.
      auto check = [&](const std::string& n) {
        if (n.empty() || n.find('/') != std::string::npos || n.find("..") != std::string::npos)
          throw FormatError(file, "bad sequence or condition name '" + n + "'");
      };
      check(q.stem);
      for (const auto& c : q.conditions) check(c);
      m.sequences.push_back(std::move(q));
    }
  } catch (const FormatError&) {
    throw;
  } catch (const std::exception& e) {
    throw FormatError(file, std::string("malformed test record: ") + e.what());
  }
  return m;
}

}  // namespace codetalker::eval
