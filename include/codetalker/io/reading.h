// Every reader runs its parse inside guard_reading(name, ...): a size in a file that the
// parser let through but the machine cannot hold (std::bad_alloc) or a container cannot
// represent (std::length_error) ends as a FormatError naming the file, like every other
// defect of the file, instead of a bare "std::bad_alloc" from whoever called the reader.
#pragma once

#include <new>
#include <stdexcept>
#include <string>
#include <utility>

#include "codetalker/io/error.h"

namespace codetalker::io {

[[noreturn]] inline void throw_out_of_memory(const std::string& name) {
  throw FormatError(name, "out of memory while reading it (the sizes it states need more memory than is available)");
}

template <typename Parse>
auto guard_reading(const std::string& name, Parse&& parse) -> decltype(parse()) {
  try {
    return std::forward<Parse>(parse)();
  } catch (const std::bad_alloc&) {
    throw_out_of_memory(name);
  } catch (const std::length_error& e) {
    throw FormatError(name, std::string("a size it states is too large to hold (") + e.what() + ")");
  }
}

}  // namespace codetalker::io
