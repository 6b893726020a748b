// Errors raised by codetalker. Every message names the file (when there is one)
// and what is wrong with it, so a CLI can print it as is.
#pragma once

#include <stdexcept>
#include <string>

namespace codetalker {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A file that cannot be read or is malformed: "<path>: <what>".
class FormatError : public Error {
 public:
  FormatError(const std::string& path, const std::string& what)
      : Error(path.empty() ? what : path + ": " + what), path_(path) {}
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

}  // namespace codetalker
