// Scalars as the original's configs spell them: YAML 1.1's plain-scalar rules (as PyYAML
// resolves them: 0x/0o/0b/sexagesimal ints, .inf, yes/no/on/off) and Python literals (the
// original's argparse overrides go through ast.literal_eval). Both make a ConfigValue.
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <regex>
#include <string>

#include "codetalker/io/config.h"
#include "codetalker/io/error.h"

namespace codetalker::io {

// ------------------------------------------------------ YAML 1.1 (PyYAML) rules

namespace {

std::string strip_underscores(const std::string& s) {
  std::string out;
  for (char c : s) if (c != '_') out += c;
  return out;
}

// Parses digits in `base` into a magnitude; false on overflow or bad digit.
bool parse_uint(const std::string& d, int base, uint64_t* out) {
  if (d.empty()) return false;
  uint64_t v = 0;
  for (char c : d) {
    int x;
    if (c >= '0' && c <= '9') x = c - '0';
    else if (c >= 'a' && c <= 'f') x = c - 'a' + 10;
    else if (c >= 'A' && c <= 'F') x = c - 'A' + 10;
    else return false;
    if (x >= base) return false;
    if (v > (std::numeric_limits<uint64_t>::max() - uint64_t(x)) / uint64_t(base)) return false;
    v = v * uint64_t(base) + uint64_t(x);
  }
  *out = v;
  return true;
}

bool signed_from(bool neg, uint64_t mag, int64_t* out) {
  if (!neg && mag > uint64_t(std::numeric_limits<int64_t>::max())) return false;
  if (neg && mag > uint64_t(std::numeric_limits<int64_t>::max()) + 1) return false;
  *out = neg ? int64_t(0 - mag) : int64_t(mag);
  return true;
}

const std::regex& yaml_bool_re() {
  static const std::regex re("yes|Yes|YES|no|No|NO|true|True|TRUE|false|False|FALSE|on|On|ON|off|Off|OFF");
  return re;
}
const std::regex& yaml_int_re() {
  static const std::regex re(
      "[-+]?0b[0-1_]+|[-+]?0[0-7_]+|[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+|"
      "[-+]?[1-9][0-9_]*(?::[0-5]?[0-9])+");
  return re;
}
const std::regex& yaml_float_re() {
  static const std::regex re(
      "[-+]?(?:[0-9][0-9_]*)\\.[0-9_]*(?:[eE][-+][0-9]+)?|\\.[0-9_]+(?:[eE][-+][0-9]+)?|"
      "[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\\.[0-9_]*|[-+]?\\.(?:inf|Inf|INF)|\\.(?:nan|NaN|NAN)");
  return re;
}

// PyYAML construct_yaml_int; nullopt when out of int64 range.
std::optional<int64_t> yaml_int_value(const std::string& text) {
  std::string v = strip_underscores(text);
  bool neg = false;
  if (!v.empty() && (v[0] == '-' || v[0] == '+')) { neg = v[0] == '-'; v.erase(0, 1); }
  uint64_t mag = 0;
  bool ok;
  if (v == "0") { mag = 0; ok = true; }
  else if (v.rfind("0b", 0) == 0) ok = parse_uint(v.substr(2), 2, &mag);
  else if (v.rfind("0x", 0) == 0) ok = parse_uint(v.substr(2), 16, &mag);
  else if (v[0] == '0') ok = parse_uint(v.substr(1), 8, &mag);
  else if (v.find(':') != std::string::npos) {
    mag = 0;
    ok = true;
    std::stringstream ss(v);
    std::string part;
    while (ok && std::getline(ss, part, ':')) {
      uint64_t d = 0;
      ok = parse_uint(part, 10, &d) && mag <= (std::numeric_limits<uint64_t>::max() - d) / 60;
      if (ok) mag = mag * 60 + d;
    }
  } else ok = parse_uint(v, 10, &mag);
  int64_t out;
  if (!ok || !signed_from(neg, mag, &out)) return std::nullopt;
  return out;
}

double yaml_float_value(const std::string& text) {
  std::string v = strip_underscores(text);
  for (auto& c : v) c = char(std::tolower(static_cast<unsigned char>(c)));
  double sign = 1;
  if (!v.empty() && (v[0] == '-' || v[0] == '+')) { if (v[0] == '-') sign = -1; v.erase(0, 1); }
  if (v == ".inf") return sign * std::numeric_limits<double>::infinity();
  if (v == ".nan") return std::numeric_limits<double>::quiet_NaN();
  if (v.find(':') != std::string::npos) {
    double value = 0;
    std::stringstream ss(v);
    std::string part;
    while (std::getline(ss, part, ':')) value = value * 60 + std::strtod(part.c_str(), nullptr);
    return sign * value;
  }
  return sign * std::strtod(v.c_str(), nullptr);
}

}  // namespace

bool is_yaml_int(const std::string& text) { return std::regex_match(text, yaml_int_re()); }

ConfigValue resolve_yaml_scalar(const std::string& t) {
  if (t.empty() || t == "~" || t == "null" || t == "Null" || t == "NULL") return ConfigValue::none();
  if (t.size() > 64) return ConfigValue::of_string(t);  // no number/bool is that long
  if (std::regex_match(t, yaml_bool_re())) {
    const char c = char(std::tolower(static_cast<unsigned char>(t[0])));
    return ConfigValue::of_bool(c == 'y' || c == 't' || (c == 'o' && (t[1] == 'n' || t[1] == 'N')));
  }
  if (std::regex_match(t, yaml_int_re())) {
    if (auto v = yaml_int_value(t)) return ConfigValue::of_int(*v);
    return ConfigValue::of_string(t);  // caller reports out-of-range ints
  }
  if (std::regex_match(t, yaml_float_re())) return ConfigValue::of_float(yaml_float_value(t));
  return ConfigValue::of_string(t);
}

// ------------------------------------------------------- Python literal_eval

namespace {

struct PyParser {
  const std::string& s;
  size_t p = 0;
  int depth = 0;
  bool unsupported = false;  // parsed, but a value we cannot represent

  void ws() { while (p < s.size() && (s[p] == ' ' || s[p] == '\t' || s[p] == '\n' || s[p] == '\r')) ++p; }
  bool eat(char c) {
    ws();
    if (p < s.size() && s[p] == c) { ++p; return true; }
    return false;
  }
  static bool ident_char(char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_'; }

  std::optional<ConfigValue> value() {
    if (++depth > 64) return std::nullopt;
    auto v = value_inner();
    --depth;
    return v;
  }

  std::optional<ConfigValue> value_inner() {
    ws();
    if (p >= s.size()) return std::nullopt;
    const char c = s[p];
    if (c == '[' || c == '(') return sequence(c == '[' ? ']' : ')');
    if (c == '{') return dict();
    if (c == '+' || c == '-') {
      const bool neg = c == '-';  // one sign only: literal_eval rejects "--3"
      ++p;
      ws();
      auto v = number();
      if (!v) return std::nullopt;
      if (v->type == ConfigType::Int) {
        if (neg) {
          if (v->i == std::numeric_limits<int64_t>::min()) { unsupported = true; return v; }
          v->i = -v->i;
        }
      } else {
        if (neg) v->f = -v->f;
      }
      return v;
    }
    if (std::isdigit(static_cast<unsigned char>(c)) || (c == '.' && p + 1 < s.size() && std::isdigit(static_cast<unsigned char>(s[p + 1]))))
      return number();
    if (c == '\'' || c == '"') return string_run();
    if (std::isalpha(static_cast<unsigned char>(c)) || c == '_') {
      size_t q = p;
      while (q < s.size() && ident_char(s[q])) ++q;
      const std::string id = s.substr(p, q - p);
      if (q < s.size() && (s[q] == '\'' || s[q] == '"')) {
        std::string lower = id;
        for (auto& ch : lower) ch = char(std::tolower(static_cast<unsigned char>(ch)));
        if (lower == "r" || lower == "u") return string_run();
        if (lower == "b" || lower == "f" || lower == "rb" || lower == "br") { unsupported = true; }
        return std::nullopt;
      }
      p = q;
      if (id == "None") return ConfigValue::none();
      if (id == "True") return ConfigValue::of_bool(true);
      if (id == "False") return ConfigValue::of_bool(false);
      return std::nullopt;  // a name: ValueError
    }
    return std::nullopt;
  }

  std::optional<ConfigValue> sequence(char close) {
    ++p;
    std::vector<ConfigValue> items;
    bool comma = false;
    for (;;) {
      if (eat(close)) break;
      if (!items.empty() && !comma) return std::nullopt;
      auto v = value();
      if (!v) return std::nullopt;
      items.push_back(std::move(*v));
      comma = eat(',');
      if (!comma) {
        if (!eat(close)) return std::nullopt;
        break;
      }
    }
    if (close == ')' && items.size() == 1 && !comma) return std::move(items[0]);  // (x) is x
    return ConfigValue::of_list(std::move(items));
  }

  std::optional<ConfigValue> dict() {
    ++p;
    ConfigValue d;
    d.type = ConfigType::Map;
    if (eat('}')) return d;
    for (;;) {
      auto k = value();
      if (!k) return std::nullopt;
      if (!eat(':')) { unsupported = true; return std::nullopt; }  // a set, or bad syntax
      auto v = value();
      if (!v) return std::nullopt;
      if (k->type != ConfigType::String) { unsupported = true; return std::nullopt; }
      bool replaced = false;
      for (auto& kv : d.map) if (kv.first == k->s) { kv.second = *v; replaced = true; }
      if (!replaced) d.map.emplace_back(k->s, std::move(*v));
      if (eat('}')) return d;
      if (!eat(',')) return std::nullopt;
      if (eat('}')) return d;
    }
  }

  std::optional<ConfigValue> number() {
    const size_t start = p;
    while (p < s.size() && (std::isalnum(static_cast<unsigned char>(s[p])) || s[p] == '_' || s[p] == '.' ||
                            ((s[p] == '+' || s[p] == '-') && p > start && (s[p - 1] == 'e' || s[p - 1] == 'E'))))
      ++p;
    const std::string t = s.substr(start, p - start);
    static const std::regex dec("(?:[1-9](?:_?[0-9])*|0(?:_?0)*)");
    static const std::regex hex("0[xX](?:_?[0-9a-fA-F])+");
    static const std::regex oct("0[oO](?:_?[0-7])+");
    static const std::regex bin("0[bB](?:_?[01])+");
    static const std::regex flt(
        "(?:(?:[0-9](?:_?[0-9])*)?\\.[0-9](?:_?[0-9])*|[0-9](?:_?[0-9])*\\.)(?:[eE][-+]?[0-9](?:_?[0-9])*)?|"
        "[0-9](?:_?[0-9])*[eE][-+]?[0-9](?:_?[0-9])*");
    if (t.size() > 400) return std::nullopt;
    const std::string d = strip_underscores(t);
    uint64_t mag = 0;
    bool is_int = true, ok = false;
    if (std::regex_match(t, dec)) ok = parse_uint(d, 10, &mag);
    else if (std::regex_match(t, hex)) ok = parse_uint(d.substr(2), 16, &mag);
    else if (std::regex_match(t, oct)) ok = parse_uint(d.substr(2), 8, &mag);
    else if (std::regex_match(t, bin)) ok = parse_uint(d.substr(2), 2, &mag);
    else if (std::regex_match(t, flt)) is_int = false;
    else {
      if (!t.empty() && (t.back() == 'j' || t.back() == 'J')) unsupported = true;  // complex
      return std::nullopt;
    }
    if (!is_int) return ConfigValue::of_float(std::strtod(d.c_str(), nullptr));
    int64_t v = 0;
    if (!ok || !signed_from(false, mag, &v)) { unsupported = true; return ConfigValue::of_int(0); }
    return ConfigValue::of_int(v);
  }

  // One or more adjacent string literals.
  std::optional<ConfigValue> string_run() {
    std::string out;
    bool any = false;
    for (;;) {
      ws();
      size_t q = p;
      bool raw = false;
      if (q < s.size() && (s[q] == 'r' || s[q] == 'R' || s[q] == 'u' || s[q] == 'U')) {
        raw = s[q] == 'r' || s[q] == 'R';
        ++q;
      }
      if (q >= s.size() || (s[q] != '\'' && s[q] != '"')) break;
      p = q;
      if (!one_string(raw, &out)) return std::nullopt;
      any = true;
    }
    if (!any) return std::nullopt;
    return ConfigValue::of_string(out);
  }

  bool one_string(bool raw, std::string* out) {
    const char q = s[p];
    if (s.compare(p, 3, std::string(3, q)) == 0) {  // triple-quoted
      p += 3;
      for (;;) {
        if (p >= s.size()) return false;
        if (s.compare(p, 3, std::string(3, q)) == 0) { p += 3; return true; }
        if (!string_char(raw, out, true)) return false;
      }
    }
    ++p;
    for (;;) {
      if (p >= s.size() || s[p] == '\n') return false;
      if (s[p] == q) { ++p; return true; }
      if (!string_char(raw, out, false)) return false;
    }
  }

  bool string_char(bool raw, std::string* out, bool triple) {
    const char c = s[p++];
    if (c != '\\') { *out += c; return true; }
    if (p >= s.size()) return false;
    const char e = s[p++];
    if (raw) { *out += '\\'; *out += e; return true; }
    switch (e) {
      case '\n': return true;
      case '\\': *out += '\\'; return true;
      case '\'': *out += '\''; return true;
      case '"': *out += '"'; return true;
      case 'a': *out += '\a'; return true;
      case 'b': *out += '\b'; return true;
      case 'f': *out += '\f'; return true;
      case 'n': *out += '\n'; return true;
      case 'r': *out += '\r'; return true;
      case 't': *out += '\t'; return true;
      case 'v': *out += '\v'; return true;
      case 'x': {
        if (p + 2 > s.size()) return false;
        uint64_t v;
        if (!parse_uint(s.substr(p, 2), 16, &v)) return false;
        p += 2;
        append_utf8(uint32_t(v), out);
        return true;
      }
      case 'u': case 'U': {
        const size_t n = e == 'u' ? 4 : 8;
        if (p + n > s.size()) return false;
        uint64_t v;
        if (!parse_uint(s.substr(p, n), 16, &v) || v > 0x10FFFF) return false;
        p += n;
        append_utf8(uint32_t(v), out);
        return true;
      }
      default:
        if (e >= '0' && e <= '7') {
          uint32_t v = uint32_t(e - '0');
          for (int k = 0; k < 2 && p < s.size() && s[p] >= '0' && s[p] <= '7'; ++k) v = v * 8 + uint32_t(s[p++] - '0');
          append_utf8(v, out);
          return true;
        }
        (void)triple;
        *out += '\\';
        *out += e;
        return true;
    }
  }

  static void append_utf8(uint32_t cp, std::string* out) {
    if (cp < 0x80) *out += char(cp);
    else if (cp < 0x800) { *out += char(0xC0 | (cp >> 6)); *out += char(0x80 | (cp & 0x3F)); }
    else if (cp < 0x10000) {
      *out += char(0xE0 | (cp >> 12)); *out += char(0x80 | ((cp >> 6) & 0x3F)); *out += char(0x80 | (cp & 0x3F));
    } else {
      *out += char(0xF0 | (cp >> 18)); *out += char(0x80 | ((cp >> 12) & 0x3F));
      *out += char(0x80 | ((cp >> 6) & 0x3F)); *out += char(0x80 | (cp & 0x3F));
    }
  }
};

}  // namespace

std::optional<ConfigValue> parse_python_literal(const std::string& text) {
  PyParser parser{text};
  auto v = parser.value();
  // A bare top-level tuple: "1, 2" (trailing comma allowed).
  if (v && parser.eat(',')) {
    std::vector<ConfigValue> items{std::move(*v)};
    for (;;) {
      parser.ws();
      if (parser.p == text.size()) break;
      auto next = parser.value();
      if (!next) { v.reset(); break; }
      items.push_back(std::move(*next));
      if (!parser.eat(',')) break;
    }
    if (v) v = ConfigValue::of_list(std::move(items));
  }
  parser.ws();
  if (parser.unsupported) {
    throw Error("cannot represent the Python literal " + text + " (complex, bytes, set or an int beyond 64 bits)");
  }
  if (!v || parser.p != text.size()) return std::nullopt;
  return v;
}

}  // namespace codetalker::io
