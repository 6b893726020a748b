// A head inside a larger mesh (a character's whole body in one mesh): the parts of the mesh
// where a head may be, and a fit of such a part made a fit of the whole mesh, its other
// vertices still (docs/RETARGET.md, "A head in a larger mesh").
#pragma once

#include <string>
#include <vector>

#include "codetalker/io/mesh.h"
#include "codetalker/retarget.h"

namespace codetalker::retarget {

struct MeshRegion {
  io::Mesh mesh;                        // the part: its vertices and the triangles wholly inside it
  std::vector<int32_t> vertex;          // the whole mesh's index of each of its vertices
  std::vector<char> triangle_inside;    // per triangle of the whole mesh: one of the part's (same order)
  std::string description;              // "the top 20 % of the mesh along +y (5,183 of 21,023 vertices)"
};

// Whether the mesh is elongated enough to hold a head in one end (a body, standing or in a
// T-pose): its bounding box's longest side at least 2.5 times its shortest.
bool may_hold_a_head(const io::Mesh& mesh);

// The parts to look in, most likely first: the top 20 %, then 35 %, of the mesh along each
// direction of its bounding box's two longest axes (+y and +z, the usual up axes, first).
// Parts with fewer than 100 vertices are left out.
std::vector<MeshRegion> head_regions(const io::Mesh& mesh);

// `part`, a fit onto region.mesh, as a fit onto the whole `mesh`: its vertices outside the
// part keep still (weight 0), the part's cut (if any) carried over, the identity the whole
// mesh's. Throws Error if the part's fit changed its triangle count (not expected).
Fit fit_of_whole(Fit part, const io::Mesh& mesh, const MeshRegion& region);

}  // namespace codetalker::retarget
