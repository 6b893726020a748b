// Web pages embedded in the binary at build time by cmake/embed_files.cmake, so an
// installed `codetalker` needs no data files: the study page (web/study) and the
// animation viewer (web/viewer with three.js from npm).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace codetalker::serve {

struct EmbeddedFile {
  const char* name;  // URL path below the page's root, e.g. "index.html", "three/three.module.js"
  const char* data;
  size_t size;
};
const std::vector<EmbeddedFile>& embedded_files();  // the study page
// The viewer; empty when the build found no three.js (web/viewer/node_modules: scripts/setup.sh).
const std::vector<EmbeddedFile>& viewer_files();

}  // namespace codetalker::serve
