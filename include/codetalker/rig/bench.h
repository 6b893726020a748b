// `codetalker bench --rig`: frames per second of the rig solve (Rig::solve: bounded least
// squares per frame, warm-started) on each rig, for smooth weight curves and for a pose that
// jumps every 4 frames (the warm start's hardest case). docs/RIG.md, "Measured".
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "codetalker/rig.h"

namespace codetalker::rig {

struct BenchOptions {
  // Rig files (default mesh pick: the most morph targets). Empty: a synthetic rig of 52
  // smooth targets on the bundled head (models/synth_face.ply).
  std::vector<std::string> rigs;
  std::string synthetic_base = "models/synth_face.ply";
  int64_t frames = 3000;
  SolveOptions solve;
  bool quiet = false;
};

// Prints the table. Throws what Rig::load throws for a bad file.
void run_bench(const BenchOptions& options, std::ostream& out);

}  // namespace codetalker::rig
