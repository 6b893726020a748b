#include "codetalker/serve/process.h"

#include <fstream>
#include <string>

namespace codetalker::serve {

double process_rss_mb(int pid) {
  std::ifstream in(pid ? "/proc/" + std::to_string(pid) + "/status" : std::string("/proc/self/status"));
  std::string key;
  while (in >> key) {
    if (key == "VmRSS:") {
      double kb = 0;
      in >> kb;
      return kb / 1024;
    }
    in.ignore(1 << 20, '\n');
  }
  return 0;
}

}  // namespace codetalker::serve
