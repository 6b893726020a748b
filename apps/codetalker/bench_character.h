// `bench --rig`'s end-to-end rows: `predict --rig` in process on each rig file (docs/RIG.md).
#pragma once

#include <ostream>
#include <string>
#include <vector>

namespace codetalker::cli {

// Per rig: the bundled model loaded, the fit of its face onto the rig computed (and cached, in
// a temporary copy's folder) then read back from the cache, an eSpeak sentence animated, and
// the frames retargeted and solved; seconds of each and in all. Rigs empty: a line saying so.
void predict_rig_bench(const std::vector<std::string>& rigs, std::ostream& out, bool quiet);

}  // namespace codetalker::cli
