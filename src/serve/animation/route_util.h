// What the animation server's routes share: query checks, and uploads — decoders read files, so an
// upload is written to a private temporary folder (removed with the server), read there, and
// removed; error messages name what the client sent, never a server path.
#pragma once

#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <initializer_list>
#include <string>
#include <vector>

#include "../http_util.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::serve {

// A private temporary folder for uploads (decoders read files), removed with the server.
class TempDir {
 public:
  explicit TempDir(const std::string& parent) {
    std::string base = parent;
    if (base.empty()) {
      const char* t = std::getenv("TMPDIR");
      base = t && *t ? t : "/tmp";
    }
    std::string tmpl = (std::filesystem::path(base) / "codetalker-serve-XXXXXX").string();
    if (!::mkdtemp(tmpl.data())) throw Error("serve: cannot create a temporary folder in " + base);
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  // A new file name inside (the caller removes it; FileGuard does).
  std::string file(const std::string& ext) { return (std::filesystem::path(path_) / ("u" + std::to_string(++n_) + ext)).string(); }

 private:
  std::string path_;
  std::atomic<uint64_t> n_{0};
};

struct FileGuard {
  std::string path;
  ~FileGuard() {
    std::error_code ec;
    if (!path.empty()) std::filesystem::remove(path, ec);
  }
};

inline void write_bytes(const std::string& path, const std::string& bytes) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw HttpError{500, "cannot write a temporary file"};
  const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  if (std::fclose(f) != 0 || !ok) throw HttpError{500, "cannot write a temporary file"};
}

inline std::string read_bytes(const std::string& path) {
  const std::vector<uint8_t> b = io::read_file(path);
  return std::string(b.begin(), b.end());
}

// "<temp path>: reason" → "<what>: reason": clients never see server paths.
inline std::string rename_source(std::string message, const std::string& path, const std::string& what) {
  for (size_t at; (at = message.find(path)) != std::string::npos;) message.replace(at, path.size(), what);
  return message;
}

// The query parameters a route accepts; anything else is a 400 naming it.
inline void check_params(const Request& req, std::initializer_list<const char*> allowed) {
  for (const auto& kv : req.params) {
    bool ok = false;
    for (const char* a : allowed) ok |= kv.first == a;
    if (!ok) {
      std::string list;
      for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      throw HttpError{400, "unknown parameter '" + utf8_prefix(kv.first, 64) + "' (accepted: " + list + ")"};
    }
  }
}

// Runs a handler: a library Error → 400 (bad input it found). HttpError and anything else
// are answered by HttpServer (500 with the message logged, not sent).
template <typename F>
void guarded(F&& f) {
  try {
    f();
  } catch (const HttpError&) {
    throw;
  } catch (const Error& e) {
    throw HttpError{400, e.what()};
  }
}

}  // namespace codetalker::serve
