#include "codetalker/io/file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>

#include "codetalker/io/error.h"
#include "codetalker/io/reading.h"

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
    guard_reading(path, [&] { out.reserve(static_cast<size_t>(st.st_size)); });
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

namespace {
// Live private (copy-on-write) mappings, start → size, for release_mapped_pages.
std::map<uintptr_t, uint64_t>& private_maps() {
  static auto* maps = new std::map<uintptr_t, uint64_t>;
  return *maps;
}
std::mutex& private_maps_mutex() {
  static auto* m = new std::mutex;
  return *m;
}
}  // namespace

MappedFile map_file(const std::string& path, bool copy_on_write) {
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
  void* p = ::mmap(nullptr, m.size, copy_on_write ? PROT_READ | PROT_WRITE : PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (p == MAP_FAILED) throw FormatError(path, "cannot memory-map: " + errno_text());
#ifdef MADV_POPULATE_READ
  // The caller reads the whole file (CRC, then tensors): map its pages in one call rather than
  // one page fault per few pages. Without breaking copy-on-write (unlike MAP_POPULATE); kernels
  // before 5.14 refuse it, harmlessly.
  if (copy_on_write) ::madvise(p, m.size, MADV_POPULATE_READ);
#endif
  const uint64_t size = m.size;
  if (copy_on_write) {
    std::lock_guard<std::mutex> g(private_maps_mutex());
    private_maps()[reinterpret_cast<uintptr_t>(p)] = size;
  }
  m.data = std::shared_ptr<const uint8_t>(static_cast<const uint8_t*>(p), [size, copy_on_write](const uint8_t* q) {
    if (copy_on_write) {
      std::lock_guard<std::mutex> g(private_maps_mutex());
      private_maps().erase(reinterpret_cast<uintptr_t>(q));
    }
    ::munmap(const_cast<uint8_t*>(q), size);
  });
  return m;
}

void release_mapped_pages(const void* p, size_t n) {
  const uintptr_t a = reinterpret_cast<uintptr_t>(p), page = static_cast<uintptr_t>(sysconf(_SC_PAGESIZE));
  const uintptr_t first = (a + page - 1) / page * page;
  uintptr_t last = (a + n) / page * page;
  if (last <= first) return;
  std::lock_guard<std::mutex> g(private_maps_mutex());
  auto it = private_maps().upper_bound(a);
  if (it == private_maps().begin()) return;
  --it;  // the mapping starting at or before p
  if (a + n > it->first + it->second) return;  // not wholly inside it
  // A page written since the mapping is an anonymous copy-on-write copy: MADV_DONTNEED would
  // revert it to the file's bytes. /proc/self/pagemap says which pages are still the file's
  // (bit 61: file page) or not there (bit 63 clear, not swapped: bit 62 clear); only runs of
  // those go. Without pagemap nothing goes.
  const int fd = ::open("/proc/self/pagemap", O_RDONLY | O_CLOEXEC);
  if (fd < 0) return;
  constexpr uint64_t kPresent = uint64_t(1) << 63, kSwapped = uint64_t(1) << 62, kFilePage = uint64_t(1) << 61;
  uint64_t entries[4096];
  uintptr_t run = first;  // start of the current run of releasable pages
  for (uintptr_t at = first; at < last;) {
    const size_t count = std::min<uintptr_t>(4096, (last - at) / page);
    const ssize_t got = ::pread(fd, entries, count * sizeof(uint64_t), static_cast<off_t>(at / page * sizeof(uint64_t)));
    if (got != static_cast<ssize_t>(count * sizeof(uint64_t))) {
      last = at;  // pagemap unreadable from here: release what was checked
      break;
    }
    for (size_t i = 0; i < count; ++i, at += page) {
      const uint64_t e = entries[i];
      if ((e & kSwapped) || ((e & kPresent) && !(e & kFilePage))) {  // written: keep it
        if (run < at) ::madvise(reinterpret_cast<void*>(run), at - run, MADV_DONTNEED);
        run = at + page;
      }
    }
  }
  ::close(fd);
  if (run < last) ::madvise(reinterpret_cast<void*>(run), last - run, MADV_DONTNEED);
}

namespace {

// Makes a finished rename durable: the new directory entry is only on disk once the
// directory itself is fsync'ed.
void fsync_parent_dir(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : slash == 0 ? "/" : path.substr(0, slash);
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;  // e.g. no read permission on the folder: the rename itself still happened
  ::fsync(fd);
  ::close(fd);
}

mode_t creation_mode() {  // what fopen(path, "w") would give: 0666 less the umask
  const mode_t mask = ::umask(0);
  ::umask(mask);
  return 0666 & ~mask;
}

}  // namespace

int create_temporary_beside(const std::string& path, std::string* tmp) {
  if (path.find('\0') != std::string::npos) throw FormatError(path, "output path contains a NUL byte");
  // mkostemp opens with O_EXCL: never another process's file, never a symlink planted
  // under a predictable name.
  *tmp = path + ".tmp.XXXXXX";
  int fd = ::mkostemp(tmp->data(), O_CLOEXEC);
  if (fd < 0) throw FormatError(path, "cannot create a temporary file beside it: " + errno_text());
  ::fchmod(fd, creation_mode());
  return fd;
}

// Fault injection for tests: CODETALKER_FAULT_COMMIT_DELAY_MS (at most 10 s) holds every
// finished temporary that long before its rename, so a test can SIGKILL a process inside a
// save on any file system (where fsync is instant, a save is otherwise over in microseconds).
static void fault_commit_delay() {
  static const long ms = [] {
    const char* v = std::getenv("CODETALKER_FAULT_COMMIT_DELAY_MS");
    return v ? std::clamp(std::strtol(v, nullptr, 10), 0L, 10000L) : 0L;
  }();
  if (ms > 0) ::usleep(static_cast<useconds_t>(ms * 1000));
}

void commit_temporary(const std::string& tmp, const std::string& path) {
  fault_commit_delay();
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = errno_text();
    ::unlink(tmp.c_str());
    throw FormatError(path, "cannot rename temporary file into place: " + why);
  }
  fsync_parent_dir(path);
}

void write_file_atomic(const std::string& path, const std::function<void(std::FILE*)>& write) {
  std::string tmp;
  const int fd = create_temporary_beside(path, &tmp);
  std::FILE* f = ::fdopen(fd, "wb");
  if (!f) {
    const std::string why = errno_text();
    ::close(fd);
    ::unlink(tmp.c_str());
    throw FormatError(path, "cannot open " + tmp + ": " + why);
  }
  try {
    write(f);
    if (std::fflush(f) != 0 || std::ferror(f)) throw FormatError(path, "write failed: " + errno_text());
    if (::fsync(fileno(f)) != 0) throw FormatError(path, "fsync failed: " + errno_text());
  } catch (...) {
    std::fclose(f);
    ::unlink(tmp.c_str());
    throw;
  }
  if (std::fclose(f) != 0) {
    const std::string why = errno_text();
    ::unlink(tmp.c_str());
    throw FormatError(path, "write failed: " + why);
  }
  commit_temporary(tmp, path);
}

void write_file_atomic(const std::string& path, const void* data, size_t size) {
  write_file_atomic(path, [&](std::FILE* f) {
    if (size && std::fwrite(data, 1, size, f) != size) throw FormatError(path, "write failed: " + errno_text());
  });
}

void remove_stale_temporaries(const std::string& dir) {
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    const size_t p = n.rfind(".tmp.");
    if (p == std::string::npos || p == 0 || n.size() != p + 11) continue;
    if (std::all_of(n.begin() + long(p) + 5, n.end(), [](char c) { return std::isalnum(static_cast<unsigned char>(c)); }))
      std::filesystem::remove(e.path(), ec);
  }
}

// ---------------------------------------------------------------- OutputSet

namespace {

namespace fs = std::filesystem;

std::vector<fs::path> entries_of(const fs::path& dir) {  // listed first: the loop then moves them away
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) out.push_back(e.path());
  return out;
}

// Moves `from` (a file or folder) to `to`, merging a folder into an existing one.
void move_into_place(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  if (fs::is_directory(from) && fs::is_directory(to, ec)) {
    for (const fs::path& e : entries_of(from)) move_into_place(e, to / e.filename());
    fs::remove(from, ec);
    return;
  }
  if (std::rename(from.c_str(), to.c_str()) != 0)
    throw FormatError(to.string(), "cannot move the finished output into place: " + errno_text());
}

}  // namespace

std::string OutputSet::stage(const std::string& path) {
  if (committed_) throw Error("OutputSet::stage after commit: " + path);
  if (path.empty()) throw Error("OutputSet::stage: empty output path");
  if (path.find('\0') != std::string::npos) throw FormatError(path, "output path contains a NUL byte");
  fs::path p = fs::path(path).lexically_normal();
  if (!p.has_filename()) p = p.parent_path();  // "out/" names the folder "out"
  const std::string name = p.filename().string();
  if (name.empty() || name == "." || name == "..") throw FormatError(path, "not a name an output can have");
  const fs::path folder = p.has_parent_path() ? p.parent_path() : fs::path(".");
  // Create the missing folders above it one by one, remembering them for a failure's clean-up.
  std::vector<fs::path> missing;
  std::error_code ec;
  for (fs::path f = folder; !f.empty() && !fs::exists(f, ec); f = f.parent_path()) {
    missing.push_back(f);
    if (!f.has_parent_path() || f.parent_path() == f) break;
  }
  for (auto it = missing.rbegin(); it != missing.rend(); ++it) {
    if (::mkdir(it->c_str(), 0777) != 0 && errno != EEXIST)
      throw FormatError(path, "cannot create the folder " + it->string() + ": " + errno_text());
    created_.push_back(it->string());
  }
  if (!fs::is_directory(folder, ec)) throw FormatError(path, folder.string() + " is not a folder");
  auto same = std::find_if(stagings_.begin(), stagings_.end(), [&](const Staging& s) {
    return fs::equivalent(s.folder, folder, ec);
  });
  if (same == stagings_.end()) {
    std::string staging = (folder / ".staging.tmp.XXXXXX").string();
    if (!::mkdtemp(staging.data()))
      throw FormatError(path, "cannot create a staging folder in " + folder.string() + ": " + errno_text());
    stagings_.push_back({folder.string(), staging});
    same = stagings_.end() - 1;
  }
  return (fs::path(same->staging) / name).string();
}

void OutputSet::commit() {
  if (committed_) return;
  for (const Staging& s : stagings_) {
    for (const fs::path& e : entries_of(s.staging)) move_into_place(e, fs::path(s.folder) / e.filename());
    std::error_code ec;
    fs::remove(s.staging, ec);
    fsync_parent_dir((fs::path(s.staging)).string());
  }
  committed_ = true;
}

OutputSet::~OutputSet() {
  std::error_code ec;
  for (const Staging& s : stagings_) fs::remove_all(s.staging, ec);  // after a commit: already gone
  if (committed_) return;
  for (auto it = created_.rbegin(); it != created_.rend(); ++it) fs::remove(*it, ec);  // only if empty
}

}  // namespace codetalker::io
