// Readers under a memory limit: a well-formed file bigger than the memory left to the
// process ends as an error naming the file (io/reading.h), never as a bare std::bad_alloc.
// Each reader runs in a forked child whose address space is capped a little above what
// mapping the file needs, so decoding it must fail to allocate.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <new>
#include <string>

#include "codetalker/io/array.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

using namespace codetalker;
namespace fs = std::filesystem;

namespace {

constexpr int64_t kValues = 12 << 20;  // 48 MB of float32

// The child's verdict, as its exit status.
enum Outcome { kRead = 0, kNamedOutOfMemory = 1, kUnnamedError = 2, kBadAllocEscaped = 3, kOther = 4 };

uint64_t address_space_bytes() {
  std::ifstream statm("/proc/self/statm");
  uint64_t pages = 0;
  statm >> pages;
  return pages * uint64_t(sysconf(_SC_PAGESIZE));
}

// Runs read(path) in a child limited to its current address space + `headroom` bytes.
int read_with_headroom(const std::string& path, uint64_t headroom, const std::function<void(const std::string&)>& read) {
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const uint64_t limit = address_space_bytes() + headroom;
    rlimit rl{limit, limit};
    if (setrlimit(RLIMIT_AS, &rl) != 0) _exit(kOther);
    int outcome = kOther;
    try {
      read(path);
      outcome = kRead;
    } catch (const FormatError& e) {
      const std::string what = e.what();
      outcome = what.rfind(path + ": ", 0) == 0 && what.find("out of memory") != std::string::npos ? kNamedOutOfMemory
                                                                                                  : kUnnamedError;
    } catch (const std::bad_alloc&) {
      outcome = kBadAllocEscaped;
    } catch (...) {
      outcome = kOther;
    }
    _exit(outcome);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

struct Reader {
  const char* name;
  std::function<void(const std::string&)> write, read;
};

TEST(MemoryLimits, EveryReaderNamesTheFileWhenItsContentDoesNotFit) {
  const std::string dir = test::temp_dir("memory_limits");
  std::vector<float> values(size_t(kValues), 0.25f);
  const Reader readers[] = {
      {"npy", [&](const std::string& p) { io::write_npy(p, io::Array::from_floats(values, {kValues})); },
       [](const std::string& p) { io::read_npy(p); }},
      {"pkl",
       [&](const std::string& p) { io::pickle::save_array_dict(p, {{"face", io::Array::from_floats(values, {kValues / 3, 3})}}); },
       [](const std::string& p) { io::pickle::load_array_dict(p); }},
      {"ply",
       [&](const std::string& p) {
         io::Mesh m;
         m.vertices = values;
         m.faces = {0, 1, 2};
         io::write_ply(p, m, true);
       },
       [](const std::string& p) { io::read_ply(p); }},
      {"wav", [&](const std::string& p) { io::write_wav(p, values, 16000); },  // 24 MB of int16, 48 MB decoded
       [](const std::string& p) { io::read_audio(p); }},
  };
  for (const Reader& r : readers) {
    const std::string path = dir + "/big." + r.name;
    r.write(path);
    const uint64_t size = fs::file_size(path);
    // Plenty of room: the reader succeeds in the child (the harness itself works).
    EXPECT_EQ(read_with_headroom(path, 8 * size + (256u << 20), r.read), kRead) << r.name;
    // Room to map the file, not to decode it.
    EXPECT_EQ(read_with_headroom(path, size + size / 2, r.read), kNamedOutOfMemory) << r.name;
    fs::remove(path);
  }
}

}  // namespace
