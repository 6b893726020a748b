#include "codetalker/runtime.h"

#include "codetalker/io/error.h"

#include <dlfcn.h>
#include <malloc.h>
#include <unistd.h>

#include <cerrno>
#include <climits>
#include <cstdlib>

#include <ATen/Parallel.h>
#include <ATen/Version.h>
#include <torch/version.h>

#include <fstream>
#include <shared_mutex>
#include <sstream>

namespace codetalker {

namespace {

// OpenBLAS entry points, looked up at run time: the BLAS behind libblas.so.3 is
// chosen by Debian's alternatives system, not at link time.
using GetInt = int (*)();
using SetInt = void (*)(int);
using GetStr = char* (*)();

template <typename F>
F blas_symbol(const char* name) {
  return reinterpret_cast<F>(dlsym(RTLD_DEFAULT, name));
}

std::string loaded_library(const std::string& needle) {
  std::ifstream maps("/proc/self/maps");
  std::string line;
  while (std::getline(maps, line)) {
    auto slash = line.find('/');
    if (slash == std::string::npos) continue;
    std::string path = line.substr(slash);
    if (path.find(needle) != std::string::npos) return path;
  }
  return "";
}

}  // namespace

int requested_threads(int threads) {
  if (threads > 0) return threads;
  const char* env = std::getenv("CODETALKER_THREADS");
  if (!env || !*env) return 0;
  char* end = nullptr;
  errno = 0;
  const long n = std::strtol(env, &end, 10);
  if (*end != '\0' || errno != 0 || n < 1 || n > 1024)
    throw Error(std::string("CODETALKER_THREADS='") + env + "': expected a thread count from 1 to 1024");
  return static_cast<int>(n);
}

void configure_runtime(int threads) {
  threads = requested_threads(threads);
  at::set_num_threads(1);
  // glibc serves large blocks with fresh mmap'd pages and returns them on free, so every
  // forward pass page-faults its activations in again (measured: wav2vec2 over a 60 s clip
  // 16.6 s with the defaults, 6.8 s with freed memory kept in the heap for reuse).
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, INT_MAX);
  mallopt(M_TOP_PAD, 256 << 20);
  if (threads > 0)
    if (auto set = blas_symbol<SetInt>("openblas_set_num_threads")) set(threads);
}

int compute_threads() {
  static const auto get = blas_symbol<GetInt>("openblas_get_num_threads");
  const int n = get ? get() : at::get_num_threads();
  return n > 0 ? n : 1;
}

void park_blas_threads() {
  // OpenBLAS's own fork handler: joins the pool; exec_blas starts it again when needed.
  static const auto shutdown = blas_symbol<GetInt>("blas_thread_shutdown_");
  if (shutdown) shutdown();
}

namespace {
std::shared_mutex& blas_sections() {
  static auto* m = new std::shared_mutex;  // never destroyed: sections may end during exit
  return *m;
}
}  // namespace

BlasSection::BlasSection() { blas_sections().lock_shared(); }

BlasSection::~BlasSection() {
  auto& m = blas_sections();
  m.unlock_shared();
  if (m.try_lock()) {  // no section is alive, so no thread is inside a product
    park_blas_threads();
    m.unlock();
  }
}

RuntimeInfo runtime_info() {
  RuntimeInfo info;
  info.version = CODETALKER_VERSION;
  info.torch_version = TORCH_VERSION;
  info.torch_threads = at::get_num_threads();
  info.cores = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
  std::string lib = loaded_library("libblas.so");
  std::string openblas = loaded_library("libopenblas");
  if (auto cfg = blas_symbol<GetStr>("openblas_get_config")) {
    info.blas = "OpenBLAS " + std::string(cfg());
    if (!openblas.empty()) info.blas += " (" + openblas + ")";
    if (auto n = blas_symbol<GetInt>("openblas_get_num_threads")) info.blas_threads = n();
  } else {
    info.blas = lib.empty() ? "unknown" : lib;
    info.blas_is_reference = lib.find("/blas/") != std::string::npos;
  }
  return info;
}

std::string format_runtime_info(const RuntimeInfo& info) {
  std::ostringstream os;
  os << "codetalker " << info.version << "\n"
     << "LibTorch   " << info.torch_version << "\n"
     << "BLAS       " << info.blas << "\n"
     << "threads    LibTorch intra-op " << info.torch_threads << ", BLAS "
     << (info.blas_threads ? std::to_string(info.blas_threads) : std::string("?")) << ", cores "
     << info.cores << "\n";
  if (info.blas_is_reference)
    os << "WARNING    the reference BLAS is in use (~30x slower): apt-get install libopenblas-dev\n";
  return os.str();
}

double peak_rss_mb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return 0;
}

}  // namespace codetalker
