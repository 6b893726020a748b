// One number in printf style, for the reports and tables that eval, the study
// report and ablate print.
#pragma once

#include <cstdio>
#include <string>

namespace codetalker::eval {

inline std::string format_number(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

}  // namespace codetalker::eval
