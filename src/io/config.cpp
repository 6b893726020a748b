// Config (config.h): the original's YAML configs loaded section by section into typed entries,
// their argparse-style overrides, and saving them back; how scalar text becomes a value is
// config_scalars.cpp.
#include "codetalker/io/config.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <sstream>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::io {

// ---------------------------------------------------------------- ConfigValue

ConfigValue ConfigValue::of_bool(bool v) {
  ConfigValue c;
  c.type = ConfigType::Bool;
  c.b = v;
  return c;
}
ConfigValue ConfigValue::of_int(int64_t v) {
  ConfigValue c;
  c.type = ConfigType::Int;
  c.i = v;
  return c;
}
ConfigValue ConfigValue::of_float(double v) {
  ConfigValue c;
  c.type = ConfigType::Float;
  c.f = v;
  return c;
}
ConfigValue ConfigValue::of_string(std::string v) {
  ConfigValue c;
  c.type = ConfigType::String;
  c.s = std::move(v);
  return c;
}
ConfigValue ConfigValue::of_list(std::vector<ConfigValue> v) {
  ConfigValue c;
  c.type = ConfigType::List;
  c.list = std::move(v);
  return c;
}

bool ConfigValue::operator==(const ConfigValue& o) const {
  if (type != o.type) return false;
  switch (type) {
    case ConfigType::None: return true;
    case ConfigType::Bool: return b == o.b;
    case ConfigType::Int: return i == o.i;
    case ConfigType::Float: return f == o.f || (std::isnan(f) && std::isnan(o.f));
    case ConfigType::String: return s == o.s;
    case ConfigType::List: return list == o.list;
    case ConfigType::Map: return map == o.map;
    default: return false;
  }
}

namespace {

std::string format_float(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[40];
  for (int prec = 1; prec <= 17; ++prec) {
    std::snprintf(buf, sizeof buf, "%.*g", prec, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  std::string s = buf;
  const bool has_exp = s.find('e') != std::string::npos;
  if (s.find('.') == std::string::npos) {
    if (has_exp) s.insert(s.find('e'), ".0");
    else s += ".0";
  }
  return s;
}

std::string py_quote(const std::string& s) {
  std::string out = "'";
  for (unsigned char c : s) {
    if (c == '\'' || c == '\\') { out += '\\'; out += char(c); }
    else if (c == '\n') out += "\\n";
    else if (c < 0x20 || c == 0x7f) { char b[8]; std::snprintf(b, sizeof b, "\\x%02x", c); out += b; }
    else out += char(c);
  }
  return out + "'";
}

}  // namespace

std::string ConfigValue::repr() const {
  switch (type) {
    case ConfigType::None: return "None";
    case ConfigType::Bool: return b ? "True" : "False";
    case ConfigType::Int: return std::to_string(i);
    case ConfigType::Float: return format_float(f);
    case ConfigType::String: return py_quote(s);
    case ConfigType::List: {
      std::string out = "[";
      for (size_t k = 0; k < list.size(); ++k) out += (k ? ", " : "") + list[k].repr();
      return out + "]";
    }
    case ConfigType::Map: {
      std::string out = "{";
      for (size_t k = 0; k < map.size(); ++k) out += (k ? ", " : "") + py_quote(map[k].first) + ": " + map[k].second.repr();
      return out + "}";
    }
    default: return "?";
  }
}

const char* config_type_name(ConfigType t) {
  switch (t) {
    case ConfigType::None: return "NoneType";
    case ConfigType::Bool: return "bool";
    case ConfigType::Int: return "int";
    case ConfigType::Float: return "float";
    case ConfigType::String: return "str";
    case ConfigType::List: return "list";
    case ConfigType::Map: return "dict";
    case ConfigType::IntList: return "list of int";
    case ConfigType::StringList: return "list of str";
    case ConfigType::Any: return "any";
  }
  return "?";
}

// ------------------------------------------------------------------- loading

namespace {

struct Converter {
  const std::string& name;
  size_t nodes = 0;

  ConfigValue convert(const YAML::Node& n, int depth, const std::string& where) {
    if (++nodes > Config::kMaxNodes) throw FormatError(name, "YAML document has too many nodes (aliases?)");
    if (depth > Config::kMaxDepth) throw FormatError(name, where + ": YAML nesting deeper than " + std::to_string(Config::kMaxDepth));
    switch (n.Type()) {
      case YAML::NodeType::Undefined:
      case YAML::NodeType::Null:
        return ConfigValue::none();
      case YAML::NodeType::Scalar: return scalar(n, where);
      case YAML::NodeType::Sequence: {
        std::vector<ConfigValue> items;
        for (const auto& it : n) items.push_back(convert(it, depth + 1, where));
        return ConfigValue::of_list(std::move(items));
      }
      case YAML::NodeType::Map: {
        ConfigValue m;
        m.type = ConfigType::Map;
        for (const auto& kv : n) {
          const std::string k = key_text(kv.first, where);
          ConfigValue v = convert(kv.second, depth + 1, where + "." + k);
          bool replaced = false;
          for (auto& e : m.map) if (e.first == k) { e.second = v; replaced = true; }  // PyYAML: last wins
          if (!replaced) m.map.emplace_back(k, std::move(v));
        }
        return m;
      }
    }
    return ConfigValue::none();
  }

  std::string key_text(const YAML::Node& k, const std::string& where) {
    if (k.Type() == YAML::NodeType::Null) return "None";
    if (k.Type() != YAML::NodeType::Scalar) throw FormatError(name, where + ": mapping keys must be scalars");
    return k.Scalar();
  }

  ConfigValue scalar(const YAML::Node& n, const std::string& where) {
    const std::string& text = n.Scalar();
    const std::string& tag = n.Tag();
    if (tag == "!" ) return ConfigValue::of_string(text);  // quoted
    ConfigValue v;
    if (tag == "?" || tag.empty()) {
      v = resolve_yaml_scalar(text);
      if (v.type == ConfigType::String && is_yaml_int(text) && text.size() <= 64) {
        throw FormatError(name, where + ": integer " + text + " is out of the 64-bit range");
      }
      return v;
    }
    const std::string pre = "tag:yaml.org,2002:";
    const std::string t = tag.rfind(pre, 0) == 0 ? tag.substr(pre.size()) : tag;
    if (t == "str") return ConfigValue::of_string(text);
    v = resolve_yaml_scalar(text);
    const bool ok = (t == "null" && v.type == ConfigType::None) || (t == "bool" && v.type == ConfigType::Bool) ||
                    (t == "int" && v.type == ConfigType::Int) ||
                    (t == "float" && (v.type == ConfigType::Float || v.type == ConfigType::Int));
    if (!ok) throw FormatError(name, where + ": unsupported tag or value '" + tag + " " + text + "'");
    if (t == "float" && v.type == ConfigType::Int) v = ConfigValue::of_float(double(v.i));
    return v;
  }
};

std::string describe_expected(ConfigType t) {
  switch (t) {
    case ConfigType::None: return "None";
    case ConfigType::Bool: return "a boolean";
    case ConfigType::Int: return "an integer";
    case ConfigType::Float: return "a number";
    case ConfigType::String: return "a string";
    case ConfigType::List: return "a list";
    case ConfigType::Map: return "a mapping";
    case ConfigType::IntList: return "a list of integers";
    case ConfigType::StringList: return "a string or a list of strings";
    case ConfigType::Any: return "any value";
  }
  return "?";
}

std::string shown(const ConfigValue& v) {
  if (v.type == ConfigType::String) return "'" + v.s + "'";
  if (v.type == ConfigType::None) return "None (empty)";
  return "'" + v.repr() + "'";
}

bool matches(const ConfigValue& v, ConfigType t) {
  switch (t) {
    case ConfigType::Any: return true;
    case ConfigType::Float: return v.type == ConfigType::Float || v.type == ConfigType::Int;
    case ConfigType::IntList:
      if (v.type != ConfigType::List) return false;
      for (const auto& e : v.list) if (e.type != ConfigType::Int) return false;
      return true;
    case ConfigType::StringList:
      if (v.type == ConfigType::String) return true;
      if (v.type != ConfigType::List) return false;
      for (const auto& e : v.list) if (e.type != ConfigType::String) return false;
      return true;
    default: return v.type == t;
  }
}

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const bool same = std::tolower(static_cast<unsigned char>(a[i - 1])) == std::tolower(static_cast<unsigned char>(b[j - 1]));
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (same ? 0 : 1)});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

}  // namespace

Config Config::from_string(const std::string& text, const std::string& name) {
  if (text.size() > kMaxBytes) {
    throw FormatError(name, "config is " + std::to_string(text.size()) + " bytes; refusing more than " +
                                std::to_string(kMaxBytes));
  }
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw FormatError(name, std::string("invalid YAML: ") + e.what());
  } catch (const std::exception& e) {
    throw FormatError(name, std::string("invalid YAML: ") + e.what());
  }
  Config cfg;
  cfg.source_ = name;
  try {
    if (root.Type() == YAML::NodeType::Null || root.Type() == YAML::NodeType::Undefined) {
      throw FormatError(name, "empty config (expected sections such as DATA:, NETWORK:, TRAIN:)");
    }
    if (root.Type() != YAML::NodeType::Map) {
      throw FormatError(name, "top level must be a mapping of sections (DATA:, NETWORK:, ...)");
    }
    Converter conv{name};
    std::map<std::string, bool> seen_sections;
    for (const auto& sec : root) {
      const std::string section = conv.key_text(sec.first, "top level");
      if (seen_sections.count(section)) throw FormatError(name, "section '" + section + "' appears twice");
      seen_sections[section] = true;
      if (sec.second.Type() == YAML::NodeType::Null) continue;  // an empty section
      if (sec.second.Type() != YAML::NodeType::Map) {
        throw FormatError(name, "section '" + section + "' must be a mapping of keys, not " +
                                    (sec.second.Type() == YAML::NodeType::Sequence ? "a list" : "a scalar"));
      }
      for (const auto& kv : sec.second) {
        const std::string key = conv.key_text(kv.first, section);
        ConfigValue v = conv.convert(kv.second, 1, section + "." + key);
        auto it = cfg.entries_.find(key);
        if (it != cfg.entries_.end()) {
          if (it->second.section == section) throw FormatError(name, "key '" + key + "' appears twice in section '" + section + "'");
          throw FormatError(name, "key '" + key + "' appears in both section '" + it->second.section +
                                      "' and section '" + section + "' (keys share one flat namespace)");
        }
        cfg.order_.push_back(key);
        cfg.entries_[key] = Entry{section, std::move(v), name, std::nullopt, std::nullopt};
      }
    }
  } catch (const FormatError&) {
    throw;
  } catch (const YAML::Exception& e) {
    throw FormatError(name, std::string("invalid YAML: ") + e.what());
  }
  return cfg;
}

Config Config::load(const std::string& path) {
  const std::vector<uint8_t> bytes = read_file(path, kMaxBytes + 1);
  if (bytes.size() > kMaxBytes) throw FormatError(path, "config file larger than " + std::to_string(kMaxBytes) + " bytes");
  Config cfg = from_string(std::string(bytes.begin(), bytes.end()), path);
  const std::string base = path_base(path);
  for (auto& kv : cfg.entries_) resolve_path(kv.first, kv.second, base);
  return cfg;
}

// ------------------------------------------------------------------- access

std::string Config::suggest(const std::string& key) const {
  std::string best;
  size_t best_d = std::numeric_limits<size_t>::max();
  for (const auto& k : order_) {
    const size_t d = edit_distance(key, k);
    if (d < best_d) { best_d = d; best = k; }
  }
  if (best.empty() || best_d > std::max<size_t>(2, key.size() / 3)) return "";
  return " (did you mean '" + best + "'?)";
}

const Config::Entry& Config::entry(const std::string& key) const {
  auto it = entries_.find(key);
  if (it == entries_.end()) throw FormatError(source_, "no config key '" + key + "'" + suggest(key));
  return it->second;
}

void Config::type_error(const std::string& key, const char* expected) const {
  const Entry& e = entry(key);
  throw FormatError(e.origin, "key '" + key + "' must be " + expected + ", got " + shown(e.value));
}

bool Config::has(const std::string& key) const { return entries_.count(key) != 0; }
bool Config::is_null(const std::string& key) const { return entry(key).value.type == ConfigType::None; }
std::vector<std::string> Config::keys() const { return order_; }
const ConfigValue& Config::get(const std::string& key) const { return entry(key).value; }
const std::string& Config::section_of(const std::string& key) const { return entry(key).section; }

int64_t Config::get_int(const std::string& key) const {
  const ConfigValue& v = get(key);
  if (v.type != ConfigType::Int) type_error(key, "an integer");
  return v.i;
}
double Config::get_double(const std::string& key) const {
  const ConfigValue& v = get(key);
  if (v.type == ConfigType::Int) return double(v.i);
  if (v.type != ConfigType::Float) type_error(key, "a number");
  return v.f;
}
bool Config::get_bool(const std::string& key) const {
  const ConfigValue& v = get(key);
  if (v.type != ConfigType::Bool) type_error(key, "a boolean");
  return v.b;
}
std::string Config::get_string(const std::string& key) const {
  const ConfigValue& v = get(key);
  if (v.type != ConfigType::String) type_error(key, "a string");
  return v.s;
}
std::vector<std::string> Config::get_string_list(const std::string& key) const {
  const ConfigValue& v = get(key);
  std::vector<std::string> out;
  if (v.type == ConfigType::String) {
    std::istringstream ss(v.s);
    std::string w;
    while (ss >> w) out.push_back(w);
    return out;
  }
  if (!matches(v, ConfigType::StringList)) type_error(key, "a string or a list of strings");
  for (const auto& e : v.list) out.push_back(e.s);
  return out;
}
std::vector<int64_t> Config::get_int_list(const std::string& key) const {
  const ConfigValue& v = get(key);
  if (v.type == ConfigType::Int) return {v.i};
  if (!matches(v, ConfigType::IntList)) type_error(key, "a list of integers");
  std::vector<int64_t> out;
  for (const auto& e : v.list) out.push_back(e.i);
  return out;
}

int64_t Config::get_int(const std::string& key, int64_t def) const {
  return (!has(key) || is_null(key)) ? def : get_int(key);
}
double Config::get_double(const std::string& key, double def) const {
  return (!has(key) || is_null(key)) ? def : get_double(key);
}
bool Config::get_bool(const std::string& key, bool def) const {
  return (!has(key) || is_null(key)) ? def : get_bool(key);
}
std::string Config::get_string(const std::string& key, const std::string& def) const {
  return (!has(key) || is_null(key)) ? def : get_string(key);
}

// ---------------------------------------------------------------- overrides

void Config::set(const std::string& full_key, const std::string& text) {
  const std::string origin = "command line";
  const auto dot = full_key.find_last_of('.');
  const std::string key = dot == std::string::npos ? full_key : full_key.substr(dot + 1);
  auto it = entries_.find(key);
  if (it == entries_.end()) {
    throw FormatError(origin, "override of non-existent config key '" + full_key + "'" + suggest(key));
  }
  ConfigValue v;
  try {
    auto lit = parse_python_literal(text);
    v = lit ? *lit : ConfigValue::of_string(text);
  } catch (const Error& e) {
    throw FormatError(origin, "key '" + full_key + "': " + e.what());
  }
  Entry& e = it->second;
  const ConfigValue& orig = e.value;
  bool ok = v.type == orig.type || orig.type == ConfigType::None;
  if (ok && orig.type == ConfigType::None && e.declared && v.type != ConfigType::None) {
    ok = matches(v, *e.declared);
  }
  if (!ok && e.declared && orig.type != ConfigType::None && v.type == ConfigType::Int && *e.declared == ConfigType::Float) ok = true;
  if (!ok) {
    const std::string want = e.declared ? config_type_name(*e.declared) : config_type_name(orig.type);
    throw FormatError(origin, "key '" + full_key + "': type mismatch: the config has " + want + " (" + orig.repr() +
                                  "), the override is " + config_type_name(v.type) + " (" + v.repr() +
                                  ")" + (orig.type == ConfigType::Bool ? "; booleans are True/False" : ""));
  }
  if (e.declared && *e.declared == ConfigType::Float && v.type == ConfigType::Int) v = ConfigValue::of_float(double(v.i));
  e.value = std::move(v);
  e.origin = origin;
  e.written.reset();
  resolve_path(key, e, "");  // relative to the working directory
}

void Config::merge_overrides(const std::vector<std::string>& tokens) {
  if (tokens.size() % 2 != 0) {
    throw FormatError("command line", "config overrides come in KEY VALUE pairs; got " + std::to_string(tokens.size()) +
                                          " tokens (last: '" + tokens.back() + "')");
  }
  for (size_t k = 0; k < tokens.size(); k += 2) set(tokens[k], tokens[k + 1]);
}

void Config::set_value(const std::string& key, ConfigValue v, const std::string& section) {
  auto it = entries_.find(key);
  if (it == entries_.end()) {
    order_.push_back(key);
    entries_[key] = Entry{section, std::move(v), "default", std::nullopt, std::nullopt};
  } else {
    it->second.value = std::move(v);
  }
}

void Config::declare(const std::string& key, ConfigType type, ConfigValue def, const std::string& section) {
  auto it = entries_.find(key);
  if (it == entries_.end()) {
    if (def.type != ConfigType::None && !matches(def, type)) {
      throw Error("declare('" + key + "'): default " + def.repr() + " is not " + describe_expected(type));
    }
    order_.push_back(key);
    entries_[key] = Entry{section, std::move(def), "default", type, std::nullopt};
    return;
  }
  require(key, type, /*nullable=*/true);
  it->second.declared = type;
}

void Config::require(const std::string& key, ConfigType type, bool nullable) const {
  auto it = entries_.find(key);
  if (it == entries_.end()) throw FormatError(source_, "required key '" + key + "' is missing" + suggest(key));
  const ConfigValue& v = it->second.value;
  if (v.type == ConfigType::None && (nullable || type == ConfigType::None)) return;
  if (!matches(v, type)) {
    throw FormatError(it->second.origin, "key '" + key + "' must be " + describe_expected(type) + ", got " + shown(v));
  }
}

// ------------------------------------------------------------------- saving

namespace {

// A string is written plain only when it cannot be read back as anything else:
// it starts with a letter, '_' or '/' (not a digit, sign or YAML indicator such
// as '@'), and the scalar resolver calls it a string. Anything else is quoted.
bool plain_ok(const std::string& s, bool flow) {
  if (s.empty() || s.back() == ' ' || s.back() == ':') return false;
  const unsigned char first = static_cast<unsigned char>(s.front());
  if (!std::isalpha(first) && first != '_' && first != '/') return false;
  for (size_t k = 0; k < s.size(); ++k) {
    const char c = s[k];
    const bool ok = std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '/' || c == '+' ||
                    c == '-' || c == '@' || c == '=' || c == '(' || c == ')' || (c == ' ' && !flow) || c == ':';
    if (!ok) return false;
    if (c == ':' && k + 1 < s.size() && s[k + 1] == ' ') return false;
    if (c == ' ' && k + 1 < s.size() && s[k + 1] == ' ') return false;
  }
  try {
    return resolve_yaml_scalar(s).type == ConfigType::String;
  } catch (const Error&) {
    return false;  // e.g. an integer out of range: quoted, it stays a string
  }
}

std::string yaml_quote(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') { out += '\\'; out += char(c); }
    else if (c == '\n') out += "\\n";
    else if (c == '\t') out += "\\t";
    else if (c < 0x20 || c == 0x7f) { char b[8]; std::snprintf(b, sizeof b, "\\x%02x", c); out += b; }
    else out += char(c);
  }
  return out + "\"";
}

std::string yaml_key(const std::string& k) { return plain_ok(k, true) ? k : yaml_quote(k); }

std::string yaml_value(const ConfigValue& v, bool flow) {
  switch (v.type) {
    case ConfigType::None: return "null";
    case ConfigType::Bool: return v.b ? "True" : "False";
    case ConfigType::Int: return std::to_string(v.i);
    case ConfigType::Float:
      if (std::isnan(v.f)) return ".nan";
      if (std::isinf(v.f)) return v.f > 0 ? ".inf" : "-.inf";
      return format_float(v.f);
    case ConfigType::String: return plain_ok(v.s, flow) ? v.s : yaml_quote(v.s);
    case ConfigType::List: {
      std::string out = "[";
      for (size_t k = 0; k < v.list.size(); ++k) out += (k ? ", " : "") + yaml_value(v.list[k], true);
      return out + "]";
    }
    case ConfigType::Map: {
      std::string out = "{";
      for (size_t k = 0; k < v.map.size(); ++k)
        out += (k ? ", " : "") + yaml_key(v.map[k].first) + ": " + yaml_value(v.map[k].second, true);
      return out + "}";
    }
    default: return "null";
  }
}

}  // namespace

std::string Config::to_yaml() const {
  std::vector<std::string> sections;
  for (const auto& k : order_) {
    const std::string& s = entries_.at(k).section;
    if (std::find(sections.begin(), sections.end(), s) == sections.end()) sections.push_back(s);
  }
  std::string out;
  for (const auto& s : sections) {
    out += yaml_key(s) + ":\n";
    for (const auto& k : order_) {
      const Entry& e = entries_.at(k);
      if (e.section == s) out += "  " + yaml_key(k) + ": " + yaml_value(e.value, false) + "\n";
    }
    out += "\n";
  }
  return out;
}

void Config::save(const std::string& path) const {
  const std::string text = to_yaml();
  write_file_atomic(path, text.data(), text.size());
}

}  // namespace codetalker::io
