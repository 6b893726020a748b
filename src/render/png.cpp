// PNG reading/writing with libpng; see png.h.
#include "codetalker/render/png.h"

#include <png.h>

#include <csetjmp>
#include <cstdio>
#include <memory>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

namespace codetalker::render {

namespace {
[[noreturn]] void png_error_fn(png_structp png, png_const_charp msg) {
  auto* what = static_cast<std::string*>(png_get_error_ptr(png));
  if (what) *what = msg ? msg : "libpng error";
  png_longjmp(png, 1);
}
void png_warning_fn(png_structp, png_const_charp) {}
}  // namespace

void write_png(const std::string& path, const Image& image, int compression_level) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != size_t(image.width) * image.height * 3)
    throw Error("write_png: " + path + ": image buffer does not match its size");
  io::write_file_atomic(path, [&](std::FILE* f) {
    std::string what;
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &what, png_error_fn,
                                              png_warning_fn);
    if (!png) throw FormatError(path, "cannot create a PNG writer");
    png_infop info = png_create_info_struct(png);
    if (!info) {
      png_destroy_write_struct(&png, nullptr);
      throw FormatError(path, "cannot create a PNG writer");
    }
    volatile bool failed = false;
    if (setjmp(png_jmpbuf(png))) {
      failed = true;
    } else {
      png_init_io(png, f);
      png_set_compression_level(png, compression_level);
      png_set_IHDR(png, info, png_uint_32(image.width), png_uint_32(image.height), 8,
                   PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
                   PNG_FILTER_TYPE_DEFAULT);
      png_write_info(png, info);
      for (int y = 0; y < image.height; ++y)
        png_write_row(png, const_cast<png_bytep>(image.rgb.data() + size_t(y) * image.width * 3));
      png_write_end(png, nullptr);
    }
    png_destroy_write_struct(&png, &info);
    if (failed) throw FormatError(path, "PNG write failed: " + what);
  });
}

Image read_png(const std::string& path) {
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(path.c_str(), "rb"), std::fclose);
  if (!f) throw FormatError(path, "cannot open");
  unsigned char sig[8];
  if (std::fread(sig, 1, 8, f.get()) != 8 || png_sig_cmp(sig, 0, 8) != 0)
    throw FormatError(path, "not a PNG file");
  std::string what;
  png_structp png =
      png_create_read_struct(PNG_LIBPNG_VER_STRING, &what, png_error_fn, png_warning_fn);
  if (!png) throw FormatError(path, "cannot create a PNG reader");
  png_infop info = png_create_info_struct(png);
  Image img;
  std::vector<png_bytep> rows;
  volatile bool failed = false;
  if (!info || setjmp(png_jmpbuf(png))) {
    failed = true;
  } else {
    png_init_io(png, f.get());
    png_set_sig_bytes(png, 8);
    png_set_user_limits(png, 16384, 16384);
    png_read_info(png, info);
    png_set_expand(png);
    png_set_strip_16(png);
    png_set_strip_alpha(png);
    png_set_gray_to_rgb(png);
    png_read_update_info(png, info);
    img.width = int(png_get_image_width(png, info));
    img.height = int(png_get_image_height(png, info));
    if (png_get_rowbytes(png, info) != size_t(img.width) * 3) {
      what = "unexpected row layout";
      failed = true;
    } else {
      img.rgb.resize(size_t(img.width) * img.height * 3);
      rows.resize(size_t(img.height));
      for (int y = 0; y < img.height; ++y) rows[size_t(y)] = img.rgb.data() + size_t(y) * img.width * 3;
      png_read_image(png, rows.data());
      png_read_end(png, nullptr);
    }
  }
  png_destroy_read_struct(&png, &info, nullptr);
  if (failed) throw FormatError(path, "bad PNG: " + what);
  return img;
}

}  // namespace codetalker::render
