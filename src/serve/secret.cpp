#include "codetalker/serve/secret.h"

#include <sys/random.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <vector>

#include "codetalker/io/error.h"

namespace codetalker::serve {

void os_random(void* buffer, size_t size) {
  auto* p = static_cast<uint8_t*>(buffer);
  while (size > 0) {
    const ssize_t got = getrandom(p, size, 0);
    if (got < 0) {
      if (errno == EINTR) continue;
      throw Error(std::string("getrandom failed: ") + std::strerror(errno));
    }
    p += got;
    size -= static_cast<size_t>(got);
  }
}

std::string random_hex(size_t bytes) {
  std::vector<uint8_t> b(bytes);
  os_random(b.data(), b.size());
  static const char* hex = "0123456789abcdef";
  std::string t;
  t.reserve(2 * bytes);
  for (uint8_t v : b) {
    t += hex[v >> 4];
    t += hex[v & 15];
  }
  return t;
}

}  // namespace codetalker::serve
