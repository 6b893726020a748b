// The tables `codetalker ablate` writes (src/experiments/ablation_tables.cpp).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "codetalker/experiments/ablation.h"

namespace codetalker::experiments {

// A stage-II config value of a variant (its name, the key, the default when absent).
using StageTwoValue = std::function<double(const std::string& variant, const char* key, double def)>;

// Writes OUT/<table>.md and .csv (and the codebook study's plots); returns the files written.
std::vector<std::string> write_ablation_table(const AblationOptions& o, AblationTable t,
                                              const std::vector<VariantResult>& rows, const StageTwoValue& stage2_value);

// Non-empty ("degenerate (what): ...") when a stage's outputs do not move (eval::motionless):
// a still face scores plausible-looking numbers that measure nothing.
std::string still_note(const StageOutcome& s, const char* what);

}  // namespace codetalker::experiments
