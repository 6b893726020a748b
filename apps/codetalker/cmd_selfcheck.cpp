#include <iostream>

#include "codetalker/runtime.h"
#include "command.h"

namespace codetalker::cli {

Command selfcheck_command() {
  return {"selfcheck", "Print the LibTorch version, the BLAS in use and the thread counts",
          [](CLI::App& sub, const GlobalOptions&) {
            (void)sub;
            return []() {
              RuntimeInfo info = runtime_info();
              std::cout << format_runtime_info(info);
              return info.blas_is_reference ? 1 : 0;
            };
          }};
}

}  // namespace codetalker::cli
