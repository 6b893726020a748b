// Vertex regions (index lists) for the metrics: LVE's lip region, FDD's
// upper-face region, the lip-distance vertices.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace codetalker::eval {

// Parses an index list separated by commas and/or whitespace (CodeTalker's
// ", ", FaceDiffuser's ","); `name` is used in error messages. Indices are
// 0-based unless `one_based` (MATLAB lists), in which case 1 is subtracted.
// Empty lists, non-integers and negative (or, one-based, zero) entries are
// FormatErrors. Duplicates are kept, as numpy indexing keeps them.
std::vector<int64_t> parse_region_text(const std::string& text, const std::string& name, bool one_based = false);

// Reads a region from `spec`:
//   PATH.txt (or any text file)  an index list as above
//   PATH.npy                     a 1-d (or (n,1)) integer array
//   PATH.pkl:KEY                 the integer array KEY of a pickled dict (e.g. FLAME_masks.pkl:lips)
// When num_vertices > 0 every index must be < num_vertices.
std::vector<int64_t> read_region(const std::string& spec, bool one_based = false, int64_t num_vertices = 0);

// FormatError unless every index is in [0, num_vertices).
void check_region(const std::vector<int64_t>& region, int64_t num_vertices, const std::string& name);

}  // namespace codetalker::eval
