#include "command.h"

namespace codetalker::cli {

const std::vector<Command>& commands() {
  static const std::vector<Command> all = {
      train_command(),
      test_command(),
      predict_command(),
      reconstruct_command(),
      audio_features_command(),
      selfcheck_command(),
      eval_command(),
      lipdist_command(),
  };
  return all;
}

}  // namespace codetalker::cli
