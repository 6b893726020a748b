// `codetalker bench --retarget`: the time of a fit (similarity alignment + non-rigid
// registration) onto each target, and the frames per second of applying one (the sparse
// operator, one thread). docs/RETARGET.md, "Measured".
#pragma once

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

namespace codetalker::retarget {

struct BenchOptions {
  std::string source = "models/synth_face.ply";  // the template fitted
  // Target files (any scene; default mesh pick). Empty: the source itself, ×100 and turned a
  // quarter turn (always at hand).
  std::vector<std::string> targets;
  int64_t apply_vertices = 10000;  // the apply row's target: this many points on the source's surface
  int64_t apply_frames = 5000;
  bool quiet = false;
};

// Prints one table of fits and one of applies. Throws what the readers throw for a bad file.
void run_bench(const BenchOptions& options, std::ostream& out);

}  // namespace codetalker::retarget
