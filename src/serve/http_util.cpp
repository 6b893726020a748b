#include "http_util.h"

#include <algorithm>
#include <filesystem>
#include <set>
#include <vector>

#include "assets.h"

using nlohmann::json;

namespace codetalker::serve {

// ---------------------------------------------------------------- text

namespace {

// Length of the valid UTF-8 sequence starting at s[i], 0 when it is not one (overlong
// forms, surrogates and code points past U+10FFFF are invalid, as RFC 3629 says).
size_t utf8_sequence(std::string_view s, size_t i) {
  const auto b = [&](size_t k) { return static_cast<unsigned char>(s[i + k]); };
  const unsigned char c = b(0);
  if (c < 0x80) return 1;
  size_t n;
  unsigned lo = 0x80, hi = 0xBF;
  if (c >= 0xC2 && c <= 0xDF) n = 2;
  else if (c >= 0xE0 && c <= 0xEF) {
    n = 3;
    if (c == 0xE0) lo = 0xA0;
    if (c == 0xED) hi = 0x9F;
  } else if (c >= 0xF0 && c <= 0xF4) {
    n = 4;
    if (c == 0xF0) lo = 0x90;
    if (c == 0xF4) hi = 0x8F;
  } else return 0;
  if (i + n > s.size()) return 0;
  if (b(1) < lo || b(1) > hi) return 0;
  for (size_t k = 2; k < n; ++k)
    if (b(k) < 0x80 || b(k) > 0xBF) return 0;
  return n;
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// %XX decoding ('+' is a space in queries); false for a broken escape.
bool percent_decode(std::string_view in, bool plus_is_space, std::string& out) {
  out.clear();
  for (size_t i = 0; i < in.size(); ++i) {
    if (in[i] == '%') {
      if (i + 2 >= in.size()) return false;
      const int h = hex_value(in[i + 1]), l = hex_value(in[i + 2]);
      if (h < 0 || l < 0) return false;
      out += static_cast<char>(h * 16 + l);
      i += 2;
    } else out += plus_is_space && in[i] == '+' ? ' ' : in[i];
  }
  return true;
}

}  // namespace

bool valid_utf8(std::string_view s) {
  for (size_t i = 0; i < s.size();) {
    const size_t n = utf8_sequence(s, i);
    if (!n) return false;
    i += n;
  }
  return true;
}

std::string utf8_prefix(std::string_view s, size_t max_bytes) {
  if (s.size() <= max_bytes) return std::string(s);
  size_t end = max_bytes;
  while (end > 0 && (static_cast<unsigned char>(s[end]) & 0xC0) == 0x80) --end;  // back to a lead byte
  return std::string(s.substr(0, end));
}

std::string escape_text(std::string_view s) {
  static const char* hex = "0123456789abcdef";
  std::string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    const size_t n = c >= 0x80 ? utf8_sequence(s, i) : 1;
    if (c >= 0x80 && n) {
      out.append(s.substr(i, n));
      i += n;
      continue;
    }
    if (c < 0x20 || c == 0x7F || c == '\\' || c >= 0x80) {
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    } else out += static_cast<char>(c);
    ++i;
  }
  return out;
}

std::string lower_ascii(std::string_view s) {
  std::string out(s);
  for (char& c : out)
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
  return out;
}

// ---------------------------------------------------------------- requests and responses

bool Request::has_param(std::string_view key) const {
  return std::any_of(params.begin(), params.end(), [&](const auto& kv) { return kv.first == key; });
}

std::string Request::param(std::string_view key) const {
  for (const auto& kv : params)
    if (kv.first == key) return kv.second;
  return "";
}

std::string Request::header(std::string_view name) const {
  const std::string want = lower_ascii(name);
  for (const auto& kv : headers)
    if (lower_ascii(kv.first) == want) return kv.second;
  return "";
}

std::string Request::media_type() const {
  std::string t = header("Content-Type");
  t = t.substr(0, t.find(';'));
  while (!t.empty() && (t.back() == ' ' || t.back() == '\t')) t.pop_back();
  const size_t start = t.find_first_not_of(" \t");
  return lower_ascii(start == std::string::npos ? "" : t.substr(start));
}

void Response::set_header(std::string name, std::string value) {
  for (auto& kv : headers)
    if (lower_ascii(kv.first) == lower_ascii(name)) {
      kv.second = std::move(value);
      return;
    }
  headers.emplace_back(std::move(name), std::move(value));
}

void Response::set_content(std::string content, const std::string& type) {
  body = std::move(content);
  set_header("Content-Type", type);
}

void send_json(Response& res, int status, const json& body) {
  res.status = status;
  res.set_header("Cache-Control", "no-store");
  // Replacement, not an exception, for any invalid UTF-8 a message might still carry.
  res.set_content(body.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
}

void send_error(Response& res, int status, const std::string& message) {
  send_json(res, status, json{{"error", message}});
}

Fields parse_query(std::string_view query) {
  Fields out;
  std::set<std::string> seen;
  size_t start = 0;
  while (start <= query.size()) {
    size_t end = query.find('&', start);
    if (end == std::string_view::npos) end = query.size();
    const std::string_view item = query.substr(start, end - start);
    start = end + 1;
    if (item.empty()) continue;
    const size_t eq = item.find('=');
    std::string key, value;
    const std::string shown = escape_text(utf8_prefix(escape_text(item.substr(0, std::min<size_t>(eq, 64))), 64));
    if (!percent_decode(item.substr(0, eq), true, key))
      throw HttpError{400, "the query parameter '" + shown + "' has a broken %-escape"};
    if (!valid_utf8(key)) throw HttpError{400, "the query parameter name '" + shown + "' is not valid UTF-8"};
    if (eq != std::string_view::npos && !percent_decode(item.substr(eq + 1), true, value))
      throw HttpError{400, "the query parameter '" + utf8_prefix(key, 64) + "' has a broken %-escape"};
    if (!valid_utf8(value)) throw HttpError{400, "the query parameter '" + utf8_prefix(key, 64) + "' is not valid UTF-8"};
    if (!seen.insert(key).second)
      throw HttpError{400, "the query parameter '" + utf8_prefix(key, 64) + "' is given more than once"};
    out.emplace_back(std::move(key), std::move(value));
  }
  return out;
}

std::string decode_path(std::string_view path) {
  std::string out;
  if (!percent_decode(path, false, out)) throw HttpError{400, "the path has a broken %-escape"};
  if (!valid_utf8(out) || out.find('\0') != std::string::npos)
    throw HttpError{400, "the path is not valid UTF-8 text"};
  return out;
}

namespace {

// A parameter of a header like Content-Type or Content-Disposition: name=value or name="value".
std::string header_parameter(std::string_view header, std::string_view name) {
  const std::string lower = lower_ascii(header);
  size_t at = 0;
  while ((at = lower.find(std::string(name) + "=", at)) != std::string::npos) {
    const bool starts = at == 0 || lower[at - 1] == ';' || lower[at - 1] == ' ' || lower[at - 1] == '\t';
    at += name.size() + 1;
    if (!starts) continue;
    if (at < header.size() && header[at] == '"') {
      const size_t end = header.find('"', at + 1);
      if (end == std::string_view::npos) throw HttpError{400, "a multipart header has an unterminated quoted string"};
      return std::string(header.substr(at + 1, end - at - 1));
    }
    const size_t end = header.find(';', at);
    std::string v(header.substr(at, end == std::string_view::npos ? std::string_view::npos : end - at));
    while (!v.empty() && (v.back() == ' ' || v.back() == '\t')) v.pop_back();
    return v;
  }
  return "";
}

}  // namespace

std::vector<FormPart> parse_multipart(const Request& req) {
  const std::string boundary = header_parameter(req.header("Content-Type"), "boundary");
  if (boundary.empty() || boundary.size() > 70)
    throw HttpError{400, "the multipart/form-data body has no valid boundary parameter"};
  const std::string& b = req.body;
  const std::string dash = "--" + boundary;
  size_t at = b.find(dash);
  if (at == std::string::npos) throw HttpError{400, "the multipart body does not contain its boundary"};
  std::vector<FormPart> parts;
  std::set<std::string> names;
  for (;;) {
    at += dash.size();
    if (b.compare(at, 2, "--") == 0) break;  // the closing delimiter
    if (b.compare(at, 2, "\r\n") != 0) throw HttpError{400, "the multipart body is malformed after a boundary"};
    at += 2;
    const size_t head_end = b.find("\r\n\r\n", at);
    if (head_end == std::string::npos) throw HttpError{400, "a multipart part has no end of its headers"};
    FormPart part;
    for (size_t line = at; line < head_end;) {
      size_t eol = b.find("\r\n", line);
      if (eol == std::string::npos || eol > head_end) eol = head_end;
      const std::string_view text(b.data() + line, eol - line);
      const size_t colon = text.find(':');
      if (colon == std::string_view::npos) throw HttpError{400, "a multipart part has a malformed header line"};
      const std::string name = lower_ascii(text.substr(0, colon));
      const std::string_view value = text.substr(colon + 1);
      if (name == "content-disposition") {
        part.name = header_parameter(value, "name");
        part.filename = header_parameter(value, "filename");
      } else if (name == "content-type") part.content_type = std::string(value);
      line = eol + 2;
    }
    if (!valid_utf8(part.name))
      throw HttpError{400, "a multipart part name ('" + escape_text(part.name.substr(0, 64)) + "') is not valid UTF-8"};
    if (!valid_utf8(part.filename))
      throw HttpError{400, "the filename of the multipart part '" + utf8_prefix(part.name, 64) + "' is not valid UTF-8"};
    if (part.name.empty()) throw HttpError{400, "a multipart part has no name"};
    if (!names.insert(part.name).second)
      throw HttpError{400, "the multipart part '" + utf8_prefix(part.name, 64) + "' is sent more than once"};
    const size_t content = head_end + 4;
    const size_t next = b.find("\r\n" + dash, content);
    if (next == std::string::npos) throw HttpError{400, "the multipart body ends without its closing boundary"};
    part.content = b.substr(content, next - content);
    parts.push_back(std::move(part));
    at = next + 2;
  }
  return parts;
}

json parse_json_object(const std::string& body) {
  // Keys are checked while parsing: nlohmann::json keeps the last of repeated keys.
  std::vector<std::set<std::string>> keys;
  std::string repeated;
  auto check = [&](int, json::parse_event_t event, json& parsed) {
    if (event == json::parse_event_t::object_start) keys.emplace_back();
    else if (event == json::parse_event_t::object_end && !keys.empty()) keys.pop_back();
    else if (event == json::parse_event_t::key && !keys.empty() && !keys.back().insert(parsed.get<std::string>()).second &&
             repeated.empty())
      repeated = parsed.get<std::string>();
    return true;
  };
  json j = json::parse(body, check, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) throw HttpError{400, "the body must be a JSON object"};
  if (!repeated.empty()) throw HttpError{400, "the field '" + utf8_prefix(repeated, 64) + "' is given more than once"};
  return j;
}

const char* mime_of(const std::string& name) {
  const std::string ext = std::filesystem::path(name).extension().string();
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js" || ext == ".mjs") return "text/javascript; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".png") return "image/png";
  if (ext == ".webm") return "video/webm";
  if (ext == ".mp4" || ext == ".m4v") return "video/mp4";
  if (ext == ".glb") return "model/gltf-binary";
  if (ext == ".wav") return "audio/wav";
  return "application/octet-stream";
}

void serve_embedded(HttpServer& http, const std::vector<EmbeddedFile>& files,
                    const std::function<std::string(const std::string& name, std::string body)>& edit) {
  for (const EmbeddedFile& f : files) {
    const std::string name = f.name, url = name == "index.html" ? "/" : "/" + name;
    const std::string body = edit ? edit(name, std::string(f.data, f.size)) : std::string(f.data, f.size);
    const std::string mime = mime_of(name);
    Route r{"GET", url, [body, mime](const Request&, Response& res) {
              res.set_header("Cache-Control", "no-cache");
              res.set_content(body, mime);
            }};
    r.quick = r.exact = true;
    http.add(std::move(r));
  }
}

}  // namespace codetalker::serve
