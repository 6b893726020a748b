#include "codetalker/eval/region.h"

#include <algorithm>
#include <cctype>
#include <filesystem>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"

namespace codetalker::eval {

namespace {

std::vector<int64_t> finish(std::vector<int64_t> idx, const std::string& name, bool one_based) {
  if (idx.empty()) throw FormatError(name, "region has no indices");
  // Duplicates are kept: the released scripts index with the list as is
  // (FLAME_masks.pkl's "lips" repeats vertex 1590).
  for (int64_t& v : idx) {
    if (one_based) {
      if (v < 1) throw FormatError(name, "index " + std::to_string(v) + " in a one-based list (must be >= 1)");
      v -= 1;
    } else if (v < 0) {
      throw FormatError(name, "negative index " + std::to_string(v));
    }
  }
  return idx;
}

std::vector<int64_t> from_array(const io::Array& a, const std::string& name, bool one_based) {
  bool column = a.ndim() == 2 && (a.shape[0] == 1 || a.shape[1] == 1);
  if (a.ndim() != 1 && !column)
    throw FormatError(name, "region array must be 1-d, got shape " + a.shape_str());
  if (io::dtype_is_float(a.dtype) || a.dtype == io::DType::Bool)
    throw FormatError(name, std::string("region array must hold integers, got ") + io::dtype_name(a.dtype));
  std::vector<double> d = a.to_doubles();
  std::vector<int64_t> idx(d.begin(), d.end());
  return finish(std::move(idx), name, one_based);
}

}  // namespace

std::vector<int64_t> parse_region_text(const std::string& text, const std::string& name, bool one_based) {
  std::vector<int64_t> idx;
  size_t i = 0, n = text.size();
  bool need_value = false;  // after a comma
  while (i < n) {
    char c = text[i];
    if (std::isspace(static_cast<unsigned char>(c))) {
      ++i;
      continue;
    }
    if (c == ',') {
      if (need_value || idx.empty()) throw FormatError(name, "empty entry at byte " + std::to_string(i));
      need_value = true;
      ++i;
      continue;
    }
    size_t j = i;
    if (text[j] == '-' || text[j] == '+') ++j;
    size_t digits = j;
    while (j < n && std::isdigit(static_cast<unsigned char>(text[j]))) ++j;
    if (j == digits || (j < n && !std::isspace(static_cast<unsigned char>(text[j])) && text[j] != ','))
      throw FormatError(name, "not an integer index at byte " + std::to_string(i) + ": '" +
                                  text.substr(i, std::min<size_t>(16, n - i)) + "'");
    if (j - digits > 12) throw FormatError(name, "index too large at byte " + std::to_string(i));
    idx.push_back(std::stoll(text.substr(i, j - i)));
    need_value = false;
    i = j;
  }
  if (need_value) throw FormatError(name, "trailing comma");
  return finish(std::move(idx), name, one_based);
}

void check_region(const std::vector<int64_t>& region, int64_t num_vertices, const std::string& name) {
  for (int64_t v : region)
    if (v < 0 || v >= num_vertices)
      throw FormatError(name, "vertex index " + std::to_string(v) + " out of range for a mesh of " +
                                  std::to_string(num_vertices) + " vertices");
}

std::vector<int64_t> read_region(const std::string& spec, bool one_based, int64_t num_vertices) {
  std::string path = spec, key;
  size_t colon = spec.rfind(':');
  if (colon != std::string::npos && colon > 0) {
    std::string head = spec.substr(0, colon);
    std::string lower = head;
    std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
    if (lower.size() > 4 && lower.compare(lower.size() - 4, 4, ".pkl") == 0) {
      path = head;
      key = spec.substr(colon + 1);
    }
  }
  if (!std::filesystem::exists(path)) throw FormatError(path, "region file does not exist");
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  std::vector<int64_t> idx;
  if (ext == ".npy") {
    idx = from_array(io::read_npy(path), path, one_based);
  } else if (ext == ".pkl") {
    auto dict = io::pickle::load_array_dict(path);
    if (key.empty()) {
      std::string keys;
      for (const auto& kv : dict) keys += (keys.empty() ? "" : ", ") + kv.first;
      throw FormatError(path, "a pickled region needs a key: " + path + ":KEY (keys: " + keys + ")");
    }
    auto it = dict.find(key);
    if (it == dict.end()) {
      std::string keys;
      for (const auto& kv : dict) keys += (keys.empty() ? "" : ", ") + kv.first;
      throw FormatError(path, "no region '" + key + "' (keys: " + keys + ")");
    }
    idx = from_array(it->second, path + ":" + key, one_based);
  } else {
    std::vector<uint8_t> buf = io::read_file(path, uint64_t(64) << 20);
    idx = parse_region_text(std::string(buf.begin(), buf.end()), path, one_based);
  }
  if (num_vertices > 0) check_region(idx, num_vertices, spec);
  return idx;
}

}  // namespace codetalker::eval
