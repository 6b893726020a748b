// Inputs of the binding tests of retargets (C API, Python): a small FIT made with the
// library in milliseconds (no registration: every target vertex a known barycentric point
// of a source triangle, under a similarity), and a clip of smooth motion of its source.
#pragma once

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/mesh.h"
#include "codetalker/retarget.h"

namespace codetalker::test {

// Target: three points on every 7th source triangle (one target triangle each), mapped by
// target = 100 R (source) + (5, -3, 2) with R a 30 deg turn about y then 10 deg about x;
// motion weights fading from 1 to 0.2 along the target's vertices.
inline retarget::Fit small_fit(const io::Mesh& source, const std::string& source_name) {
  retarget::Fit f;
  const double a = 30 * M_PI / 180, b = 10 * M_PI / 180;
  const double ry[9] = {std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a)};
  const double rx[9] = {1, 0, 0, 0, std::cos(b), -std::sin(b), 0, std::sin(b), std::cos(b)};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += rx[r * 3 + k] * ry[k * 3 + c];
      f.rotation[r * 3 + c] = s;
    }
  f.scale = 100;
  f.translation[0] = 5, f.translation[1] = -3, f.translation[2] = 2;
  const float corners[3][3] = {{0.6f, 0.3f, 0.1f}, {0.2f, 0.5f, 0.3f}, {0.1f, 0.2f, 0.7f}};
  io::Mesh target;
  for (int64_t tri = 0; tri < source.num_faces(); tri += 7) {
    for (const auto& w : corners) {
      double p[3] = {0, 0, 0};
      for (int k = 0; k < 3; ++k) {
        const int32_t v = source.faces[static_cast<size_t>(3 * tri + k)];
        f.corner.push_back(v);
        f.bary.push_back(w[k]);
        for (int d = 0; d < 3; ++d) p[d] += w[k] * source.vertices[static_cast<size_t>(3 * v + d)];
      }
      for (int r = 0; r < 3; ++r) {
        double q = f.translation[r];
        for (int c = 0; c < 3; ++c) q += f.scale * f.rotation[r * 3 + c] * p[c];
        target.vertices.push_back(static_cast<float>(q));
      }
      target.faces.push_back(static_cast<int32_t>(target.faces.size()));
    }
  }
  const int64_t vt = target.num_vertices();
  for (int64_t j = 0; j < vt; ++j) {
    f.offset.push_back(0.f);
    f.weight.push_back(static_cast<float>(1.0 - 0.8 * double(j) / double(vt)));
  }
  f.source = retarget::identity_of(source);
  f.target = retarget::identity_of(target);
  f.source_name = source_name;
  f.target_name = "small_fit target";
  f.source_rest = source.vertices;
  f.target_rest = target.vertices;
  f.target_triangles = target.faces;
  return f;
}

// T frames (T x Vs*3) of `source`: its rest plus a smooth motion of every vertex.
inline std::vector<float> source_clip(const io::Mesh& source, int64_t T) {
  std::vector<float> out;
  const int64_t n = static_cast<int64_t>(source.vertices.size());
  for (int64_t t = 0; t < T; ++t)
    for (int64_t i = 0; i < n; ++i)
      out.push_back(source.vertices[static_cast<size_t>(i)] +
                    0.002f * static_cast<float>(std::sin(0.3 * double(t) + 0.01 * double(i))));
  return out;
}

}  // namespace codetalker::test
