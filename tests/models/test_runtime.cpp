// The runtime's thread setting: an explicit count, else $CODETALKER_THREADS, else the default.
#include <gtest/gtest.h>

#include <ATen/ops/mm.h>
#include <ATen/ops/ones.h>
#include <dirent.h>

#include <condition_variable>
#include <cstdlib>
#include <mutex>
#include <string>
#include <thread>

#include "codetalker/io/error.h"
#include "codetalker/runtime.h"

using namespace codetalker;

namespace {

// Sets $CODETALKER_THREADS for one scope and restores it.
class ThreadsVariable {
 public:
  explicit ThreadsVariable(const char* value) {
    if (const char* old = std::getenv("CODETALKER_THREADS")) old_ = old, had_ = true;
    if (value) setenv("CODETALKER_THREADS", value, 1);
    else unsetenv("CODETALKER_THREADS");
  }
  ~ThreadsVariable() {
    if (had_) setenv("CODETALKER_THREADS", old_.c_str(), 1);
    else unsetenv("CODETALKER_THREADS");
  }

 private:
  std::string old_;
  bool had_ = false;
};

// Threads of this process (/proc/self/task entries).
int threads_now() {
  int n = 0;
  if (DIR* d = opendir("/proc/self/task")) {
    while (dirent* e = readdir(d)) n += e->d_name[0] != '.';
    closedir(d);
  }
  return n;
}

TEST(Runtime, TheLastBlasSectionToEndParksThePool) {
  if (runtime_info().blas.rfind("OpenBLAS", 0) != 0) GTEST_SKIP() << "not OpenBLAS: nothing to park";
  const int before = compute_threads();
  configure_runtime(2);
  auto a = at::ones({512, 512});
  park_blas_threads();
  const int parked = threads_now();
  at::mm(a, a);  // starts the pool: one more thread
  const int running = threads_now();
  ASSERT_GT(running, parked);
  std::mutex m;
  std::condition_variable cv;
  bool inside = false, release = false;
  std::thread other([&] {
    const BlasSection s;
    at::mm(a, a);
    std::unique_lock<std::mutex> lk(m);
    inside = true;
    cv.notify_all();
    cv.wait(lk, [&] { return release; });
  });
  {
    std::unique_lock<std::mutex> lk(m);
    cv.wait(lk, [&] { return inside; });
  }
  { const BlasSection mine; }  // ends while the other thread's is alive: the pool stays
  EXPECT_EQ(threads_now(), running + 1);  // + the other thread
  {
    std::lock_guard<std::mutex> lk(m);
    release = true;
  }
  cv.notify_all();
  other.join();  // its section, the last, parked the pool
  EXPECT_EQ(threads_now(), parked);
  configure_runtime(before);
}

TEST(Runtime, ThreadsComeFromTheArgumentThenTheEnvironment) {
  {
    ThreadsVariable v(nullptr);
    EXPECT_EQ(requested_threads(0), 0);
    EXPECT_EQ(requested_threads(3), 3);
  }
  {
    ThreadsVariable v("1");
    EXPECT_EQ(requested_threads(0), 1);
    EXPECT_EQ(requested_threads(2), 2);  // an explicit count wins
  }
  for (const char* bad : {"0", "-2", "two", "4x", "99999"}) {
    ThreadsVariable v(bad);
    try {
      requested_threads(0);
      ADD_FAILURE() << bad << " accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("CODETALKER_THREADS='") + bad + "'"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
