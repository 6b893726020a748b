// Character scenes as .glb: what `retarget apply --out X.glb` and `rig solve --out W.glb`
// write (docs/RETARGET.md, docs/RIG.md), through the scene writer of gltf_scene.h.
//   - retarget: the target scene of a fit, its head (the fit's target mesh: Fit::target_rest
//     and target_triangles, so a mesh the fit cut is written cut) animated by the retargeted
//     frames, the scene's other meshes moved with it by retarget::SceneMotion (teeth with the
//     jaw, eyes with the skull), as PCA morph targets;
//   - rig: the rig scene with its meshes' own morph targets as read, the solved mesh's weights
//     per frame on a `weights` channel; another mesh with morph targets gets the weights of its
//     targets named like a solved one (others keep their default weights, no channel).
// Meshes are written in scene (world) space, nodes without transforms, with the scene's own
// materials, images and texture coordinates (a mesh without a material: a colour by its name).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/export/gltf_scene.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"

namespace codetalker::exporter {

// The scene mesh the fit's target is: the mesh named Fit::target_mesh (else the default pick).
// Throws FormatError naming the scene's file when that mesh is not the fit's target (its
// bounding box differs from the fit's target_rest by more than 0.1 % of the diagonal).
size_t fit_target_mesh(const io::Scene& scene, const retarget::Fit& fit);

// The retargeted scene: `head_frames` (num_frames × Vt*3, Vt = fit.target_rest.size()/3) on
// the fit's target, the other meshes of `scene` moved with it. `scene` may hold only the head
// (a PLY/OBJ target): then the head alone. The options' basis, tolerance, interpolation, fps
// and frames_name are taken from `options` (its meshes are ignored).
SceneGlbInput retarget_scene_input(const io::Scene& scene, const retarget::Fit& fit, const float* head_frames,
                                   int64_t num_frames, const SceneGlbInput& options);

// The rig scene animated by solved weights: `names` (K) and `weights` (num_frames × K) of
// mesh `rig_mesh` of `scene`.
SceneGlbInput rig_scene_input(const io::Scene& scene, size_t rig_mesh, const std::vector<std::string>& names,
                              const float* weights, int64_t num_frames, double fps);

// The colour a character mesh is given by its name: eyes white, teeth ivory, tongue pink,
// anything else (skin) grey as the single-mesh export.
void character_colour(const std::string& mesh_name, float rgba[4]);

}  // namespace codetalker::exporter
