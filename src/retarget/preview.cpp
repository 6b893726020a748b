// FIT.png and frame pictures: meshes brought into the source's frame (inverse similarity),
// framed by their bounding box, rendered front and side with the demo's look.
#include <algorithm>
#include <cmath>

#include "codetalker/io/error.h"
#include "codetalker/render/png.h"
#include "codetalker/render/renderer.h"
#include "codetalker/retarget.h"

namespace codetalker::retarget {

namespace {

// Target-frame points into the source's frame, then centred and scaled by `frame` (centre,
// half-extent of the box the picture shows) so the camera of demo_look() sees them whole.
std::vector<float> to_view(const Fit& f, const float* v, size_t n, const double* centre, double half) {
  std::vector<float> out(n * 3);
  for (size_t i = 0; i < n; ++i) {
    double d[3], p[3];
    for (int r = 0; r < 3; ++r) d[r] = v[3 * i + static_cast<size_t>(r)] - f.translation[r];
    for (int c = 0; c < 3; ++c) {  // R^T d / s
      p[c] = 0;
      for (int r = 0; r < 3; ++r) p[c] += f.rotation[r * 3 + c] * d[r];
      p[c] /= f.scale;
    }
    for (int c = 0; c < 3; ++c) out[3 * i + static_cast<size_t>(c)] = static_cast<float>((p[c] - centre[c]) / half * 0.14);
  }
  return out;
}

void source_frame_box(const Fit& f, const float* v, size_t n, double* centre, double* half) {
  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  const double zero[3] = {0, 0, 0};
  const std::vector<float> p = to_view(f, v, n, zero, 0.14);
  for (size_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) lo[c] = std::min(lo[c], double(p[3 * i + c])), hi[c] = std::max(hi[c], double(p[3 * i + c]));
  *half = 0;
  for (int c = 0; c < 3; ++c) centre[c] = 0.5 * (lo[c] + hi[c]), *half = std::max(*half, 0.5 * (hi[c] - lo[c]));
  if (!(*half > 0)) *half = 1;
}

render::Image views(const std::vector<float>& verts, const std::vector<int32_t>& faces, std::array<float, 3> tint) {
  render::RenderSettings s = render::demo_look(400);
  s.tint = tint;
  s.white_background = true;
  render::Renderer r(faces, static_cast<int64_t>(verts.size() / 3), s);
  render::Image front = r.render(verts.data());
  r.set_rotation({0, M_PI / 2, 0});
  render::Image side = r.render(verts.data());
  render::Image out;
  out.width = front.width * 2, out.height = front.height;
  out.rgb.resize(size_t(out.width) * out.height * 3);
  for (int y = 0; y < out.height; ++y)
    for (int x = 0; x < out.width; ++x) {
      const render::Image& src = x < front.width ? front : side;
      std::copy_n(src.pixel(x % front.width, y), 3, out.pixel(x, y));
    }
  return out;
}

}  // namespace

void write_fit_png(const std::string& path, const Fit& f) {
  if (f.fitted_source.empty()) throw Error("FIT.png: the fit holds no registered source (only a fresh fit does)");
  double centre[3], half;
  source_frame_box(f, f.target_rest.data(), f.target_rest.size() / 3, centre, &half);
  const auto target = views(to_view(f, f.target_rest.data(), f.target_rest.size() / 3, centre, half), f.target_triangles, {1, 1, 1});
  const auto source = views(to_view(f, f.fitted_source.data(), f.fitted_source.size() / 3, centre, half), f.source_triangles,
                            {0.45f, 0.7f, 1.6f});
  render::Image mix = target;
  for (size_t i = 0; i < mix.rgb.size(); ++i) mix.rgb[i] = static_cast<uint8_t>((int(target.rgb[i]) + int(source.rgb[i])) / 2);
  render::write_png(path, mix);
}

void write_frame_png(const std::string& path, const Fit& f, const float* target_vertices) {
  double centre[3], half;
  source_frame_box(f, f.target_rest.data(), f.target_rest.size() / 3, centre, &half);
  render::write_png(path, views(to_view(f, target_vertices, f.target_rest.size() / 3, centre, half), f.target_triangles, {1, 1, 1}));
}

}  // namespace codetalker::retarget
