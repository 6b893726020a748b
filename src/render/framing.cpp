// The camera for a mesh of any size and position: the datasets' released cameras when the mesh
// sits where theirs do, else a camera in front of its bounding box (include/codetalker/render/renderer.h).
#include <algorithm>
#include <cmath>

#include "codetalker/io/error.h"
#include "codetalker/render/renderer.h"

namespace codetalker::render {

namespace {

struct Box {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
};

Box bounding_box(const float* vertices, int64_t num_vertices) {
  Box b;
  for (int64_t i = 0; i < num_vertices; ++i)
    for (int k = 0; k < 3; ++k) {
      const double v = vertices[3 * i + k];
      if (!std::isfinite(v)) continue;
      b.lo[k] = std::min(b.lo[k], v), b.hi[k] = std::max(b.hi[k], v);
    }
  if (!(b.lo[0] <= b.hi[0])) throw Error("render: the mesh has no finite vertex to frame");
  return b;
}

}  // namespace

RenderSettings frame_bounding_box(RenderSettings s, const float* vertices, int64_t num_vertices, double fill) {
  const Box b = bounding_box(vertices, num_vertices);
  const double centre[2] = {0.5 * (b.lo[0] + b.hi[0]), 0.5 * (b.lo[1] + b.hi[1])};
  const double half_w = 0.5 * (b.hi[0] - b.lo[0]), half_h = 0.5 * (b.hi[1] - b.lo[1]);
  const double depth = b.hi[2] - b.lo[2];
  // The box's front face (nearest the camera, so the largest on screen) fills `fill` of the
  // image's smaller half-size, the intrinsics kept.
  const double half_px = fill * 0.5 * std::min(s.width, s.height);
  double distance = std::max(half_w * s.fx, half_h * s.fy) / half_px;
  if (!(distance > 0)) distance = std::max(depth, 1e-3);  // a point or a flat line: anything in view
  s.camera_position = {centre[0], centre[1], b.hi[2] + distance};
  s.znear = 0.05 * distance;
  s.zfar = 2.0 * (distance + depth) + s.znear;
  return s;
}

bool in_view(const RenderSettings& s, const float* vertices, int64_t num_vertices) {
  const Box b = bounding_box(vertices, num_vertices);
  const auto& c = s.camera_position;
  double lo[2] = {INFINITY, INFINITY}, hi[2] = {-INFINITY, -INFINITY};
  for (int corner = 0; corner < 8; ++corner) {
    const double p[3] = {corner & 1 ? b.hi[0] : b.lo[0], corner & 2 ? b.hi[1] : b.lo[1], corner & 4 ? b.hi[2] : b.lo[2]};
    const double z = c[2] - p[2];  // distance in front of the camera (it looks along -z)
    if (z < s.znear || z > s.zfar) return false;
    const double px[2] = {s.cx + s.fx * (p[0] - c[0]) / z, s.cy - s.fy * (p[1] - c[1]) / z};
    for (int k = 0; k < 2; ++k) lo[k] = std::min(lo[k], px[k]), hi[k] = std::max(hi[k], px[k]);
  }
  // As the datasets' heads sit in their cameras: centred (the box's middle in the image's
  // middle half), neither a speck nor a close-up (its larger side 1/4 to 2 images; FLAME's
  // neck runs off the bottom of the released frame).
  const double mid_x = 0.5 * (lo[0] + hi[0]), mid_y = 0.5 * (lo[1] + hi[1]);
  const bool centred = std::abs(mid_x - 0.5 * s.width) <= 0.25 * s.width && std::abs(mid_y - 0.5 * s.height) <= 0.25 * s.height;
  const double size = std::max((hi[0] - lo[0]) / s.width, (hi[1] - lo[1]) / s.height);
  return centred && size >= 0.25 && size <= 2.0;
}

RenderSettings camera_for_mesh(RenderSettings s, const float* vertices, int64_t num_vertices) {
  return in_view(s, vertices, num_vertices) ? s : frame_bounding_box(s, vertices, num_vertices);
}

}  // namespace codetalker::render
