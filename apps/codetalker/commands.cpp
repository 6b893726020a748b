#include "command.h"

namespace codetalker::cli {

const std::vector<Command>& commands() {
  static const std::vector<Command> all = {
      selfcheck_command(),
      render_command(),
  };
  return all;
}

}  // namespace codetalker::cli
