// Codebook usage of the stage-I VQ: counts, perplexity, dead codes, and a
// histogram (PNG/SVG plot + CSV), to see whether a codebook collapsed.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace codetalker::eval {

struct CodebookUsage {
  int64_t n_embed = 0;
  int64_t total = 0;                 // number of indices counted
  std::vector<int64_t> counts;       // n_embed
  std::vector<double> probs;         // counts / total
  double perplexity = 0;             // exp(-sum p log(p + 1e-10)), as the released quantizer
  int64_t used = 0;                  // codes with count > 0
  std::vector<int64_t> dead_codes;   // codes with count == 0, ascending
};

// Error for an index outside [0, n_embed), n_embed <= 0 or no indices.
CodebookUsage codebook_usage(const std::vector<int64_t>& indices, int64_t n_embed);

// Writes <prefix>.png, <prefix>.svg (bar histogram) and <prefix>.csv
// ("code,count,fraction"), each atomically. `title` heads the plot.
void write_codebook_usage(const std::string& prefix, const CodebookUsage& u, const std::string& title = "");
// A short human summary: totals, perplexity (of max n_embed), used/dead.
std::string format_codebook_usage(const CodebookUsage& u);

// Writes a CSV atomically: header row then rows (numbers as %.9g; empty
// strings stay empty cells).
void write_csv(const std::string& path, const std::vector<std::string>& header,
               const std::vector<std::vector<std::string>>& rows);

}  // namespace codetalker::eval
