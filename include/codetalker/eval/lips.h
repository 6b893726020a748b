// Lip distance (supplement Figure 1): the per-frame distance between an
// upper-lip and a lower-lip vertex.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/eval/metrics.h"
#include "codetalker/io/mesh.h"

namespace codetalker::eval {

struct LipPair {
  int64_t upper = -1, lower = -1;
};

// Default vertices for the known topologies, found with find_lip_pair on the
// released templates and lip regions:
//   FLAME (5023, FLAME_sample.ply + FaceDiffuser vocaset lve.txt): upper 3531, lower 3504
//   BIWI (23370, CodeTalker BIWI.ply + BIWI lve.txt):              upper 10441, lower 12933
// Returns {-1,-1} for other vertex counts.
LipPair default_lip_pair(int64_t num_vertices);

// Finds the two vertices where the upper and lower lip meet on the face's
// midline: among region vertices within `midline_tol` (fraction of the mesh's
// x extent) of the region's median x, the spatially closest pair that is at
// least `min_hops` edges apart on the mesh (so they lie on different lips).
// `upper` is the one with the larger y. Error when no such pair exists.
LipPair find_lip_pair(const io::Mesh& mesh, const std::vector<int64_t>& region, double midline_tol = 0.01,
                      int min_hops = 8);

// Per frame: ||M_t,upper - M_t,lower||.
std::vector<double> lip_distance(const Motion& m, const LipPair& p);

}  // namespace codetalker::eval
