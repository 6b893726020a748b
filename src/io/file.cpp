#include "codetalker/io/file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <random>

#include "codetalker/io/error.h"

namespace codetalker::io {

static std::string errno_text() { return std::strerror(errno); }

std::vector<uint8_t> read_file(const std::string& path, uint64_t max_bytes) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw FormatError(path, "cannot open: " + errno_text());
  std::vector<uint8_t> out;
  struct stat st {};
  if (fstat(fileno(f), &st) == 0 && S_ISDIR(st.st_mode)) {
    std::fclose(f);
    throw FormatError(path, "is a directory, not a file");
  }
  if (st.st_size > 0) {
    if (static_cast<uint64_t>(st.st_size) > max_bytes) {
      std::fclose(f);
      throw FormatError(path, "file too large (" + std::to_string(st.st_size) + " bytes, limit " +
                                  std::to_string(max_bytes) + ")");
    }
    out.reserve(static_cast<size_t>(st.st_size));
  }
  uint8_t buf[1 << 16];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) {
    if (out.size() + n > max_bytes) {
      std::fclose(f);
      throw FormatError(path, "file too large (limit " + std::to_string(max_bytes) + " bytes)");
    }
    out.insert(out.end(), buf, buf + n);
  }
  const bool err = std::ferror(f);
  std::fclose(f);
  if (err) throw FormatError(path, "read error");
  return out;
}

MappedFile map_file(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw FormatError(path, "cannot open: " + errno_text());
  struct stat st {};
  if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw FormatError(path, "not a regular file");
  }
  MappedFile m;
  m.size = static_cast<uint64_t>(st.st_size);
  if (m.size == 0) {
    ::close(fd);
    m.data = std::shared_ptr<const uint8_t>(new uint8_t[1](), std::default_delete<uint8_t[]>());
    return m;
  }
  void* p = ::mmap(nullptr, m.size, PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (p == MAP_FAILED) throw FormatError(path, "cannot memory-map: " + errno_text());
  const uint64_t size = m.size;
  m.data = std::shared_ptr<const uint8_t>(static_cast<const uint8_t*>(p),
                                          [size](const uint8_t* q) { ::munmap(const_cast<uint8_t*>(q), size); });
  return m;
}

void write_file_atomic(const std::string& path, const std::function<void(std::FILE*)>& write) {
  std::random_device rd;
  const std::string tmp = path + ".tmp" + std::to_string(::getpid()) + "_" + std::to_string(rd() % 1000000);
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw FormatError(path, "cannot create " + tmp + ": " + errno_text());
  try {
    write(f);
    if (std::fflush(f) != 0 || std::ferror(f)) throw FormatError(path, "write failed: " + errno_text());
    ::fsync(fileno(f));
  } catch (...) {
    std::fclose(f);
    std::remove(tmp.c_str());
    throw;
  }
  if (std::fclose(f) != 0) {
    std::remove(tmp.c_str());
    throw FormatError(path, "write failed: " + errno_text());
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = errno_text();
    std::remove(tmp.c_str());
    throw FormatError(path, "cannot rename temporary file into place: " + why);
  }
}

void write_file_atomic(const std::string& path, const void* data, size_t size) {
  write_file_atomic(path, [&](std::FILE* f) {
    if (size && std::fwrite(data, 1, size, f) != size) throw FormatError(path, "write failed: " + errno_text());
  });
}

}  // namespace codetalker::io
