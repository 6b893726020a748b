// The study page (web/study/*), embedded in the binary at build time by
// cmake/embed_files.cmake, so an installed `codetalker` needs no data files.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace codetalker::serve {

struct EmbeddedFile {
  const char* name;  // file name, e.g. "index.html"
  const char* data;
  size_t size;
};
const std::vector<EmbeddedFile>& embedded_files();

}  // namespace codetalker::serve
