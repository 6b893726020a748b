// A process's resident memory, for the servers' load test and their memory-bound tests.
#pragma once

namespace codetalker::serve {

// VmRSS of process `pid` (0 = this one) in MB; 0 when it cannot be read.
double process_rss_mb(int pid = 0);

}  // namespace codetalker::serve
