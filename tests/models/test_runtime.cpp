// The runtime's thread setting: an explicit count, else $CODETALKER_THREADS, else the default.
#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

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
