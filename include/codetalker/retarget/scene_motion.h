// The other meshes of a character scene moved with its head's animation: the eyes and the
// upper teeth follow the skull (the head's rigid motion: still for CodeTalker's motion,
// which has no head pose), the lower teeth and the tongue follow the jaw (a rigid motion
// fitted, per frame, to the head's lower-face vertices around them). docs/RETARGET.md,
// "The whole scene".
//
// What follows what is decided once, from the rest geometry (SceneMotion's constructor):
//   - by name: a mesh named like an eye, hair, brow, lash... follows the skull; a tongue or a
//     lower jaw/teeth/gum mesh the jaw; an upper one the skull;
//   - a teeth/gum/mouth mesh not named upper or lower is split into its connected pieces (after
//     welding coincident vertices) and each piece follows the jaw when it lies below the head's
//     lip line, else the skull. The lip line is the notch of the head's front profile between
//     the lips (or the gap between them when the mouth is open) nearest those meshes' middle
//     height, searched in front of them (facecap.glb's teeth are one upper arch: all skull);
//   - every other mesh follows the skull.
// Per frame, the skull's motion is a robust rigid fit (iteratively reweighted) of the head's
// upper part (forehead, scalp), the jaw's a robust rigid fit of the head vertices below the lip
// line near the jaw-following pieces.
//
// The head is given as it is animated (`head_rest`, Vh*3): it may differ from the scene's
// own head mesh (e.g. a fit that cut the mouth seam adds vertices); the scene's head mesh
// is not used. Coordinates: the scene's (io/scene.h: world space).
// Thread safety: a SceneMotion is immutable after construction; every const member may run
// on any number of threads at once.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/scene.h"

namespace codetalker::retarget {

struct Fit;

enum class Follow : uint8_t {
  Head = 0,   // the animated head itself (its frames as given)
  Skull = 1,  // the head's rigid motion (eyes, upper teeth, hair)
  Jaw = 2,    // the jaw's rigid motion (lower teeth, tongue)
};
const char* follow_name(Follow f);  // "head" | "skull" | "jaw"

// x' = rotation · x + translation (rotation row-major).
struct RigidMotion {
  double rotation[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  double translation[3] = {0, 0, 0};
  // n points (n*3 floats) from `in` to `out` (may be the same array).
  void apply(const float* in, int64_t n, float* out) const;
};

struct SceneMotionOptions {
  // The head's up and facing directions in scene space (unit vectors, made orthogonal).
  // Default: glTF's and the datasets' convention, y up, facing +z.
  double up[3] = {0, 1, 0};
  double front[3] = {0, 0, 1};
  // Head vertices (indices into head_rest) the skull's and the jaw's rigid motions are not
  // fitted to: pieces that are moved rigidly themselves (the teeth inside a head mesh).
  std::vector<int32_t> not_anchors;
};
// The directions of a retarget fit's target: the source template's y-up, +z-facing
// axes through the fit's rotation (a target stored in any orientation).
SceneMotionOptions scene_motion_directions(const Fit& fit);
// Those directions, and the head's pieces inside it (retarget::inside_pieces: moved rigidly
// themselves) left out of the anchors: the options for a scene whose head a Retarget of
// `fit` animates.
SceneMotionOptions scene_motion_options(const Fit& fit);

// The connected pieces of a mesh (V*3 positions, F*3 triangles), coincident vertices welded
// (glTF splits vertices at UV seams): per vertex its piece, 0..count-1.
std::vector<int32_t> connected_pieces(const std::vector<float>& positions, const std::vector<int32_t>& triangles,
                                      int32_t* count);
// The largest of those pieces (the skin of a head with teeth, eyeballs or a cavity inside);
// *sizes, when given, receives every piece's vertex count.
int32_t largest_piece(const std::vector<int32_t>& piece, int32_t count, std::vector<int64_t>* sizes = nullptr);
class SceneMotion {
 public:
  // `scene`: the character as read; `head`: the index of the animated head in
  // scene.meshes; `head_rest`: the head's rest vertices as animated (Vh*3). Throws Error
  // when `head` is out of range or head_rest is empty or not V*3.
  SceneMotion(const io::Scene& scene, size_t head, std::vector<float> head_rest,
              const SceneMotionOptions& options = {});

  size_t num_meshes() const;  // scene.meshes.size()
  size_t head() const;
  int64_t head_vertices() const;
  // Per vertex of mesh `mesh`: what it follows (the head's entry: Follow::Head, Vh entries).
  const std::vector<Follow>& follow(size_t mesh) const;
  // Whether anything follows the jaw (else the jaw's motion is never needed).
  bool has_jaw() const;
  // The lip line's height along `up` (scene units; NaN when no mouth mesh needed one).
  double lip_height() const;
  // One line per mesh: "teeth: 614 vertices, 614 follow the skull (14 pieces above the lip line)".
  std::string describe() const;

  // The skull's and the jaw's rigid motions in one head frame (Vh*3 floats, absolute
  // positions in the order of head_rest). The jaw's is the skull's when has_jaw() is false.
  void rigid_motions(const float* head_frame, RigidMotion* skull, RigidMotion* jaw) const;
  // Every mesh in one head frame: meshes[m] = V_m*3 floats (resized here); the head's entry
  // is the frame itself (Vh*3).
  void pose(const float* head_frame, std::vector<std::vector<float>>& meshes) const;
  // A whole clip (num_frames × Vh*3 floats): per mesh, num_frames × V_m*3 floats, row-major.
  std::vector<std::vector<float>> animate(const float* head_frames, int64_t num_frames) const;
  // The rest vertices of mesh `mesh` (the scene's, or head_rest for the head).
  const std::vector<float>& rest(size_t mesh) const;

 private:
  struct Anchors {  // head vertices a rigid motion is fitted to, and their weights
    std::vector<int32_t> index;
    std::vector<double> weight;
  };
  RigidMotion fit_rigid(const Anchors& anchors, const float* head_frame) const;

  size_t head_ = 0;
  std::vector<std::string> names_;
  std::vector<std::vector<float>> rest_;
  std::vector<std::vector<Follow>> follow_;
  std::vector<std::string> notes_;  // per mesh, for describe()
  Anchors skull_, jaw_;
  double lip_height_;
  double robust_scale_ = 0;  // residual (scene units) past which an anchor counts as moving on its own
};

}  // namespace codetalker::retarget
