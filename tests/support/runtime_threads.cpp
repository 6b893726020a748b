// Test binaries that run LibTorch in-process size their BLAS pool as the CLI does:
// from $CODETALKER_THREADS (scripts/test.sh sets 1, so ctest -jN runs N single-threaded
// processes on N cores instead of N pools of N threads spinning against each other).
#include "codetalker/runtime.h"

namespace {
const bool kConfigured = (codetalker::configure_runtime(0), true);
}  // namespace
