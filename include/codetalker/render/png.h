// PNG images (libpng): 8-bit RGB.
#pragma once

#include <string>

#include "codetalker/render/renderer.h"

namespace codetalker::render {

// Writes an 8-bit RGB PNG atomically (temporary file + rename).
void write_png(const std::string& path, const Image& image, int compression_level = 3);
// Reads any PNG as 8-bit RGB (palette/grey/16-bit/alpha converted, alpha dropped).
// Throws FormatError naming `path` when it is missing or not a PNG.
Image read_png(const std::string& path);

}  // namespace codetalker::render
