// FIT files: one JSON object, versioned, with both meshes' identities, the target's rest
// mesh and the per-vertex correspondence; read back with every size and index checked.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/retarget.h"

namespace codetalker::retarget {

namespace {

using nlohmann::json;
constexpr int kVersion = 1;

json residuals_json(const Residuals& r) {
  return {{"mean_percent", r.mean}, {"p95_percent", r.p95}, {"max_percent", r.max}, {"vertices", r.vertices}};
}

json mouth_json(const MouthReport& m) {
  json j = {{"state", m.state}, {"cut", m.cut}, {"cut_vertices", m.cut_vertices}, {"upper_lip_vertices", m.upper},
            {"lower_lip_vertices", m.lower}, {"width_percent", m.width}};
  if (!m.not_cut.empty()) j["not_cut"] = m.not_cut;
  return j;
}

json report_object(const FitReport& r) {
  return {{"mouth", mouth_json(r.mouth)},
          {"face", residuals_json(r.face)},
          {"overall", residuals_json(r.overall)},
          {"alignment_residual_percent", r.alignment_residual},
          {"deformation_percent", r.deformation},
          {"nose_deformation_percent", r.nose_deformation},
          {"similarity", {{"scale", r.scale},
                          {"rotation", std::vector<double>(r.rotation, r.rotation + 9)},
                          {"translation", std::vector<double>(r.translation, r.translation + 3)}}},
          {"target_diagonal", r.target_diagonal},
          {"landmark_error_percent", r.landmark_error},
          {"moving_vertices", r.moving_vertices},
          {"head_like", r.head_like},
          {"verdict", r.verdict},
          {"region", r.region},
          {"seconds", r.seconds},
          {"align_seconds", r.align_seconds},
          {"register_seconds", r.register_seconds}};
}

template <typename T>
std::vector<T> array_of(const json& j, const char* key, size_t expected, const std::string& path) {
  if (!j.contains(key) || !j[key].is_array()) throw FormatError(path, std::string("FIT lacks the array \"") + key + "\"");
  if (j[key].size() != expected)
    throw FormatError(path, std::string("FIT array \"") + key + "\" has " + std::to_string(j[key].size()) +
                                " values, expected " + std::to_string(expected));
  std::vector<T> out;
  out.reserve(expected);
  for (const auto& v : j[key]) {
    if (!v.is_number()) throw FormatError(path, std::string("FIT array \"") + key + "\" holds a value that is not a number");
    const double d = v.get<double>();
    if (!std::isfinite(d)) throw FormatError(path, std::string("FIT array \"") + key + "\" holds a value that is not finite");
    out.push_back(static_cast<T>(d));
  }
  return out;
}

MeshIdentity identity_from(const json& j, const char* key, const std::string& path) {
  if (!j.contains(key) || !j[key].is_object() || !j[key].contains("vertices") || !j[key]["vertices"].is_number_integer() ||
      !j[key].contains("hash") || !j[key]["hash"].is_string())
    throw FormatError(path, std::string("FIT lacks the identity of its ") + key + " mesh");
  const int64_t v = j[key]["vertices"].get<int64_t>();
  if (v < 1 || v > (int64_t(1) << 28)) throw FormatError(path, std::string("FIT ") + key + " vertex count out of range");
  return {v, j[key]["hash"].get<std::string>()};
}

// One end of a landmark: a vertex index (checked) or a point.
void landmark_end(const json& e, const std::string& where, int64_t vertices, int64_t* vertex, double* point,
                  const std::string& path) {
  if (e.is_number_integer()) {
    const int64_t v = e.get<int64_t>();
    if (v < 0 || v >= vertices)
      throw FormatError(path, where + ": vertex " + std::to_string(v) + " outside [0, " + std::to_string(vertices) + ")");
    *vertex = v;
    return;
  }
  if (e.is_array() && e.size() == 3 && e[0].is_number() && e[1].is_number() && e[2].is_number()) {
    for (int k = 0; k < 3; ++k) {
      point[k] = e[static_cast<size_t>(k)].get<double>();
      if (!std::isfinite(point[k])) throw FormatError(path, where + ": a coordinate is not finite");
    }
    *vertex = -1;
    return;
  }
  throw FormatError(path, where + ": must be a vertex index or [x, y, z]");
}

// A whole JSON file, parse errors named as `kind` of `path`.
json read_json(const std::string& path, uint64_t max_bytes, const char* kind) {
  const std::vector<uint8_t> bytes = io::read_file(path, max_bytes);
  try {
    return json::parse(bytes.begin(), bytes.end());
  } catch (const json::exception& e) {
    throw FormatError(path, std::string("not a ") + kind + " (JSON): " + e.what());
  }
}

// Both meshes' identities, as FIT and FIT.json write them.
void put_identities(json& j, const Fit& f) {
  j["source"] = {{"file", f.source_name}, {"vertices", f.source.vertices}, {"hash", f.source.hash}};
  j["target"] = {{"file", f.target_name}, {"mesh", f.target_mesh}, {"vertices", f.target.vertices}, {"hash", f.target.hash}};
}

}  // namespace

std::vector<Landmark> read_landmarks(const std::string& path, int64_t source_vertices, int64_t target_vertices) {
  return read_landmarks(path, source_vertices, target_vertices, {});
}

std::vector<Landmark> read_landmarks(const std::string& path, int64_t source_vertices, int64_t target_vertices,
                                     const std::vector<Landmark>& defaults) {
  const json j = read_json(path, uint64_t(1) << 26, "landmarks file");
  if (!j.is_array()) throw FormatError(path, "landmarks must be a JSON list of {\"name\", \"source\", \"target\"}");
  std::vector<Landmark> out;
  for (size_t i = 0; i < j.size(); ++i) {
    const json& e = j[i];
    const std::string where = "landmark " + std::to_string(i);
    if (!e.is_object() || !e.contains("target") || (!e.contains("source") && !e.contains("name")))
      throw FormatError(path, where + ": needs \"target\" and \"source\" (or a \"name\" of the template's default landmarks)");
    for (const auto& [key, value] : e.items())
      if (key != "name" && key != "source" && key != "target") throw FormatError(path, where + ": unknown field \"" + key + "\"");
    if (e.contains("name") && !e["name"].is_string()) throw FormatError(path, where + ": \"name\" must be a string");
    Landmark l;
    l.name = e.contains("name") ? e["name"].get<std::string>() : where;
    if (e.contains("source")) {
      landmark_end(e["source"], where + " (" + l.name + ") source", source_vertices, &l.source_vertex, l.source_point, path);
    } else {  // by name, from the template's default set
      const auto d = std::find_if(defaults.begin(), defaults.end(), [&](const Landmark& x) { return x.name == l.name; });
      if (d == defaults.end())
        throw FormatError(path, where + ": no source given and \"" + l.name + "\" is not a default landmark of the source template" +
                                    (defaults.empty() ? " (the source has no default set)" : ""));
      if (d->source_vertex < 0 || d->source_vertex >= source_vertices)
        throw FormatError(path, where + " (" + l.name + "): the default source vertex is out of range");
      l.source_vertex = d->source_vertex;
    }
    landmark_end(e["target"], where + " (" + l.name + ") target", target_vertices, &l.target_vertex, l.target_point, path);
    out.push_back(l);
  }
  if (!out.empty() && out.size() < 3) throw FormatError(path, "give at least 3 landmarks (or none)");
  return out;
}

std::vector<Landmark> default_landmarks(const std::string& dir, int64_t source_vertices) {
  std::error_code ec;
  std::vector<std::string> files;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec))
    if (entry.path().extension() == ".json") files.push_back(entry.path().string());
  std::sort(files.begin(), files.end());
  for (const std::string& file : files) {
    const json j = read_json(file, uint64_t(1) << 22, "default landmark set");
    if (!j.is_object() || !j.contains("vertices") || !j["vertices"].is_number_integer() || !j.contains("landmarks") ||
        !j["landmarks"].is_object())
      throw FormatError(file, "a default landmark set needs \"vertices\" (integer) and \"landmarks\" ({name: vertex})");
    if (j["vertices"].get<int64_t>() != source_vertices) continue;
    std::vector<Landmark> out;
    for (const auto& [name, v] : j["landmarks"].items()) {
      if (!v.is_number_integer() || v.get<int64_t>() < 0 || v.get<int64_t>() >= source_vertices)
        throw FormatError(file, "landmark \"" + name + "\": not a vertex index in [0, " + std::to_string(source_vertices) + ")");
      Landmark l;
      l.name = name;
      l.source_vertex = v.get<int64_t>();
      out.push_back(l);
    }
    return out;
  }
  return {};
}

std::string report_json(const Fit& f) {
  json j = report_object(f.report);
  put_identities(j, f);
  return j.dump(2) + "\n";
}

std::string describe(const FitReport& r) {
  char buf[768];
  std::snprintf(buf, sizeof buf,
                "similarity: scale %.4g, residual %.2f %% of the diagonal (%.4g); registration bent the face %.2f %%\n"
                "residual target -> fitted source, %% of the diagonal:\n"
                "  face    mean %.3f  p95 %.3f  max %.3f  (%lld vertices)\n"
                "  overall mean %.3f  p95 %.3f  max %.3f  (%lld vertices)\n"
                "%lld target vertices move; %s%s\n"
                "%s; %.2f s (alignment %.2f s, registration %.2f s)\n",
                r.scale, r.alignment_residual, r.target_diagonal, r.deformation, r.face.mean, r.face.p95, r.face.max,
                static_cast<long long>(r.face.vertices), r.overall.mean, r.overall.p95, r.overall.max,
                static_cast<long long>(r.overall.vertices), static_cast<long long>(r.moving_vertices),
                r.head_like ? "a head" : "NOT a head", r.landmark_error > 0 ? "" : "", r.verdict.c_str(), r.seconds, r.align_seconds, r.register_seconds);
  std::string out = buf;
  if (!r.region.empty()) out += "head found in " + r.region + "; the rest of the mesh keeps still\n";
  const MouthReport& m = r.mouth;
  if (m.state == "not found")
    out += "mouth: not found on the target (its lips follow the nearest source points)\n";
  else {
    const std::string how = m.cut ? ", cut along the fitted source's lip line (" + std::to_string(m.cut_vertices) + " new vertices)"
                            : m.state == "lips joined" ? ", not cut (" + (m.not_cut.empty() ? std::string("--no-cut") : m.not_cut) +
                                                             "): it cannot open; landmarks (--landmarks) can place the lip line"
                                                       : "";
    std::snprintf(buf, sizeof buf, "mouth: %s, %.1f %% of the diagonal wide%s; %lld / %lld target vertices follow the upper / lower lip\n",
                  m.state.c_str(), m.width, how.c_str(), static_cast<long long>(m.upper), static_cast<long long>(m.lower));
    out += buf;
  }
  if (r.landmark_error > 0) {
    std::snprintf(buf, sizeof buf, "landmark error: mean %.3f %% of the diagonal\n", r.landmark_error);
    out += buf;
  }
  return out;
}

void write_fit(const std::string& path, const Fit& f) {
  json j;
  j["format"] = "codetalker-fit";
  j["version"] = kVersion;
  put_identities(j, f);
  j["scale"] = f.scale;
  j["rotation"] = std::vector<double>(f.rotation, f.rotation + 9);
  j["translation"] = std::vector<double>(f.translation, f.translation + 3);
  j["source_rest"] = f.source_rest;
  j["target_rest"] = f.target_rest;
  j["target_triangles"] = f.target_triangles;
  j["cut_copies"] = f.cut_copies;
  j["corner"] = f.corner;
  j["bary"] = f.bary;
  j["offset"] = f.offset;
  j["weight"] = f.weight;
  j["report"] = report_object(f.report);
  const std::string text = j.dump() + "\n", report = report_json(f);
  io::write_file_atomic(path, text.data(), text.size());
  io::write_file_atomic(path + ".json", report.data(), report.size());
}

namespace {

Fit parse_fit(const std::string& path) {
  json j = read_json(path, uint64_t(1) << 31, "FIT file");
  if (!j.is_object() || j.value("format", "") != "codetalker-fit") throw FormatError(path, "not a FIT file (no \"format\": \"codetalker-fit\")");
  if (!j.contains("version") || !j["version"].is_number_integer() || j["version"].get<int>() != kVersion)
    throw FormatError(path, "FIT version is not " + std::to_string(kVersion));
  Fit f;
  f.source = identity_from(j, "source", path);
  f.target = identity_from(j, "target", path);
  f.source_name = j["source"].value("file", "");
  f.target_name = j["target"].value("file", "");
  f.target_mesh = j["target"].value("mesh", "");
  const size_t vs = static_cast<size_t>(f.source.vertices), vt_original = static_cast<size_t>(f.target.vertices);
  if (j.contains("cut_copies")) {  // the mouth cut's new vertices (absent in FITs of no cut)
    if (!j["cut_copies"].is_array() || j["cut_copies"].size() > vt_original)
      throw FormatError(path, "FIT cut_copies is not a list of at most the target's vertex count");
    f.cut_copies = array_of<int32_t>(j, "cut_copies", j["cut_copies"].size(), path);
    for (int32_t c : f.cut_copies)
      if (c < 0 || static_cast<size_t>(c) >= vt_original) throw FormatError(path, "FIT cut_copies names a vertex out of range");
  }
  const size_t vt = vt_original + f.cut_copies.size();
  if (!j.contains("scale") || !j["scale"].is_number() || !(j["scale"].get<double>() > 0))
    throw FormatError(path, "FIT scale missing or not positive");
  f.scale = j["scale"].get<double>();
  const auto rot = array_of<double>(j, "rotation", 9, path);
  std::copy(rot.begin(), rot.end(), f.rotation);
  const auto tr = array_of<double>(j, "translation", 3, path);
  std::copy(tr.begin(), tr.end(), f.translation);
  f.source_rest = array_of<float>(j, "source_rest", vs * 3, path);
  f.target_rest = array_of<float>(j, "target_rest", vt * 3, path);
  if (!j.contains("target_triangles") || !j["target_triangles"].is_array() || j["target_triangles"].size() % 3)
    throw FormatError(path, "FIT target_triangles missing or not triangles");
  f.target_triangles = array_of<int32_t>(j, "target_triangles", j["target_triangles"].size(), path);
  for (int32_t t : f.target_triangles)
    if (t < 0 || static_cast<size_t>(t) >= vt) throw FormatError(path, "FIT target triangle index out of range");
  f.corner = array_of<int32_t>(j, "corner", vt * 3, path);
  for (int32_t c : f.corner)
    if (c < 0 || static_cast<size_t>(c) >= vs) throw FormatError(path, "FIT correspondence names a source vertex out of range");
  f.bary = array_of<float>(j, "bary", vt * 3, path);
  f.offset = array_of<float>(j, "offset", vt, path);
  f.weight = array_of<float>(j, "weight", vt, path);
  // The identity is the original target's: the cut mesh mapped back (copies -> originals).
  io::Mesh original{std::vector<float>(f.target_rest.begin(), f.target_rest.begin() + static_cast<std::ptrdiff_t>(3 * vt_original)),
                    f.target_triangles};
  for (int32_t& t : original.faces)
    if (static_cast<size_t>(t) >= vt_original) t = f.cut_copies[static_cast<size_t>(t) - vt_original];
  for (size_t k = 0; k < f.cut_copies.size(); ++k)  // a copy starts where its original is
    for (size_t c = 0; c < 3; ++c)
      if (f.target_rest[3 * (vt_original + k) + c] != f.target_rest[3 * static_cast<size_t>(f.cut_copies[k]) + c])
        throw FormatError(path, "FIT cut vertex does not lie on the vertex it copies (the file was altered)");
  if (identity_of(original).hash != f.target.hash)
    throw FormatError(path, "FIT target mesh does not match its recorded hash (the file was altered)");
  if (j.contains("report") && j["report"].is_object()) {
    const json& r = j["report"];
    f.report.scale = f.scale;
    f.report.seconds = r.value("seconds", 0.0);
    f.report.verdict = r.value("verdict", "");
    f.report.head_like = r.value("head_like", true);
    f.report.region = r.value("region", "");
    if (r.contains("mouth") && r["mouth"].is_object()) {
      const json& m = r["mouth"];
      f.report.mouth.state = m.value("state", f.report.mouth.state);
      f.report.mouth.cut = m.value("cut", false);
      f.report.mouth.cut_vertices = m.value("cut_vertices", int64_t(0));
      f.report.mouth.not_cut = m.value("not_cut", "");
    }
  }
  return f;
}

}  // namespace

Fit read_fit(const std::string& path) {
  try {
    return parse_fit(path);
  } catch (const json::exception& e) {  // a field of another JSON type than a FIT's (an edited file)
    throw FormatError(path, std::string("FIT file field of the wrong type: ") + e.what());
  }
}

}  // namespace codetalker::retarget
