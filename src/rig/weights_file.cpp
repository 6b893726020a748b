#include "codetalker/rig/weights_file.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::rig {

namespace {

double rounded(float w) { return std::round(double(w) * 1e6) / 1e6; }

// Live Link Face's rotation columns after the 52 blendshapes (BlendShapeCount counts them too).
const char* const kRotations[] = {"HeadYaw",     "HeadPitch",    "HeadRoll",      "LeftEyeYaw", "LeftEyePitch",
                                  "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"};

}  // namespace

std::string weights_json(const Solution& s, double fps) {
  const ArkitMapping map = map_to_arkit(s.names);
  const size_t K = s.names.size();
  nlohmann::ordered_json j;
  j["fps"] = fps;
  j["names"] = s.names;
  nlohmann::json weights = nlohmann::json::array();
  for (int64_t t = 0; t < s.num_frames; ++t) {
    nlohmann::json row = nlohmann::json::array();
    for (size_t k = 0; k < K; ++k) row.push_back(rounded(s.frame(t)[k]));
    weights.push_back(std::move(row));
  }
  j["weights"] = std::move(weights);
  nlohmann::ordered_json arkit = nlohmann::ordered_json::object();
  for (size_t k = 0; k < K; ++k)
    if (map.arkit[k] >= 0) arkit[s.names[k]] = arkit_names()[static_cast<size_t>(map.arkit[k])];
  j["arkit"] = std::move(arkit);
  j["unmapped"] = map.unmapped;
  j["inactive"] = s.report.inactive;
  const SolveReport& r = s.report;
  j["report"] = {{"residual_percent", r.residual_percent}, {"max_vertex_error", r.max_vertex_error},
                 {"motion_rms", r.motion_rms},             {"at_zero_percent", r.at_zero_percent},
                 {"at_one_percent", r.at_one_percent},     {"mean_iterations", r.mean_iterations},
                 {"seconds", r.seconds}};
  return j.dump() + "\n";
}

std::string live_link_timecode(int64_t frame, double fps) {
  const double t = double(frame) / fps;
  const auto seconds = static_cast<int64_t>(std::floor(t + 1e-9));
  const double in_second = (t - double(seconds)) * fps;
  auto ff = static_cast<int64_t>(std::floor(in_second + 1e-6));
  auto sub = static_cast<int64_t>(std::lround((in_second - double(ff)) * 1000));
  if (sub >= 1000) sub = 999;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%02lld:%02lld:%02lld:%02lld.%03lld", static_cast<long long>(seconds / 3600),
                static_cast<long long>(seconds / 60 % 60), static_cast<long long>(seconds % 60),
                static_cast<long long>(ff), static_cast<long long>(sub));
  return buf;
}

std::string live_link_csv(const Solution& s, double fps) {
  const ArkitMapping map = map_to_arkit(s.names);
  const std::vector<std::string>& names = arkit_names();
  std::vector<int> column_of_target(names.size(), -1);  // ARKit index -> rig target
  for (size_t k = 0; k < map.arkit.size(); ++k)
    if (map.arkit[k] >= 0) column_of_target[static_cast<size_t>(map.arkit[k])] = static_cast<int>(k);
  const size_t count = names.size() + std::size(kRotations);
  std::string out = "Timecode,BlendShapeCount";
  for (const std::string& n : names) {
    out += ',';
    out += static_cast<char>(std::toupper(static_cast<unsigned char>(n[0])));
    out += n.substr(1);
  }
  for (const char* r : kRotations) (out += ',') += r;
  out += '\n';
  char buf[32];
  for (int64_t t = 0; t < s.num_frames; ++t) {
    out += live_link_timecode(t, fps);
    out += ',' + std::to_string(count);
    for (int k : column_of_target) {
      std::snprintf(buf, sizeof buf, ",%.6f", k < 0 ? 0.0 : rounded(s.frame(t)[k]));
      out += buf;
    }
    for (size_t i = 0; i < std::size(kRotations); ++i) out += ",0.000000";
    out += '\n';
  }
  return out;
}

WeightsFormat weights_format(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (ext == ".json") return WeightsFormat::Json;
  if (ext == ".csv") return WeightsFormat::Csv;
  if (ext == ".glb") return WeightsFormat::Glb;
  if (ext == ".gltf") throw FormatError(path, "the rig scene is written as a glTF binary: use .glb");
  throw FormatError(path, "unknown weights format \"" + ext + "\" (use .json, .csv or .glb)");
}

void write_weights(const std::string& path, const Solution& solution, double fps) {
  const WeightsFormat format = weights_format(path);
  if (format == WeightsFormat::Glb)
    throw Error(path + ": a .glb of the rig is written by exporter::write_rig_glb, with the rig scene");
  const std::string text = format == WeightsFormat::Json ? weights_json(solution, fps) : live_link_csv(solution, fps);
  io::write_file_atomic(path, text.data(), text.size());
}

}  // namespace codetalker::rig
