// `codetalker bench --rig` (include/codetalker/rig/bench.h).
#include "codetalker/rig/bench.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "codetalker/io/scene.h"

namespace codetalker::rig {

namespace {

std::string base_name(const std::string& path) {
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

// 52 smooth bumps on a mesh: target k moves the vertices around a random centre along a
// random direction, by up to 2 % of the mesh's size (fixed seed).
Blendshapes synthetic_rig(const std::string& base_path) {
  const io::Scene scene = io::read_scene(base_path);
  const io::SceneMesh& m = scene.meshes[io::pick_scene_mesh(scene, "")];
  Blendshapes b;
  b.source = base_path;
  b.mesh = "synthetic";
  b.base = m.positions;
  b.triangles = m.triangles;
  const size_t V = b.base.size() / 3;
  double lo[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
  for (size_t i = 0; i < V; ++i)
    for (int c = 0; c < 3; ++c) lo[c] = std::min(lo[c], double(b.base[3 * i + size_t(c)])), hi[c] = std::max(hi[c], double(b.base[3 * i + size_t(c)]));
  const double size = std::sqrt(std::pow(hi[0] - lo[0], 2) + std::pow(hi[1] - lo[1], 2) + std::pow(hi[2] - lo[2], 2));
  std::mt19937 rng(11);
  std::uniform_int_distribution<size_t> vertex(0, V - 1);
  std::normal_distribution<double> normal(0, 1);
  for (int k = 0; k < 52; ++k) {
    const size_t c = vertex(rng);
    double dir[3] = {normal(rng), normal(rng), normal(rng)};
    const double n = std::sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
    std::vector<float> d(b.base.size());
    const double radius = 0.15 * size;
    for (size_t i = 0; i < V; ++i) {
      double r2 = 0;
      for (int a = 0; a < 3; ++a) r2 += std::pow(double(b.base[3 * i + size_t(a)]) - b.base[3 * c + size_t(a)], 2);
      const double w = 0.02 * size * std::exp(-r2 / (radius * radius));
      for (int a = 0; a < 3; ++a) d[3 * i + size_t(a)] = float(w * dir[a] / n);
    }
    b.deltas.push_back(std::move(d));
    b.names.push_back("bump" + std::to_string(k));
  }
  return b;
}

// Per-frame weights in [0, 1]: smooth (each target a sine of its own rate, clipped so that
// it dwells at 0 and 1), or a new random pose every 4 frames.
std::vector<float> weight_curves(int64_t T, size_t K, bool jumps) {
  std::vector<float> w(size_t(T) * K);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> rate(K), phase(K), pose(K);
  for (size_t k = 0; k < K; ++k) rate[k] = 0.02 + 0.1 * u(rng), phase[k] = 6.283 * u(rng);
  for (int64_t t = 0; t < T; ++t)
    for (size_t k = 0; k < K; ++k) {
      if (jumps && t % 4 == 0) pose[k] = u(rng) < 0.5 ? 0.0 : u(rng);
      const double v = jumps ? pose[k] : std::clamp(0.5 + 0.7 * std::sin(rate[k] * double(t) + phase[k]), 0.0, 1.0);
      w[size_t(t) * K + k] = float(v);
    }
  return w;
}

}  // namespace

void run_bench(const BenchOptions& o, std::ostream& out) {
  out << "rig solve: bounded least squares per frame, projected Newton warm-started (Rig::solve), " << o.frames
      << " frames\n"
      << "rig                                 vertices  targets  motion     seconds  frames/s  steps/frame  residual%\n";
  std::vector<std::string> rigs = o.rigs;
  if (rigs.empty()) rigs.push_back("");
  for (const std::string& path : rigs) {
    const Rig rig = path.empty() ? Rig(synthetic_rig(o.synthetic_base), o.solve) : Rig::load(path, "", o.solve);
    const std::string label = path.empty() ? "52 bumps on " + base_name(o.synthetic_base)
                                           : base_name(path) + " " + rig.shapes().mesh;
    const size_t K = size_t(rig.num_targets()), W = size_t(rig.num_vertices() * 3);
    for (bool jumps : {false, true}) {
      const std::vector<float> weights = weight_curves(o.frames, K, jumps);
      std::vector<float> frames(size_t(o.frames) * W);
      for (int64_t t = 0; t < o.frames; ++t) {
        const std::vector<float> p = rig.pose(weights.data() + size_t(t) * K);
        std::copy(p.begin(), p.end(), frames.begin() + t * int64_t(W));
      }
      const Solution s = rig.solve(frames.data(), o.frames, int64_t(W), label);
      const SolveReport& r = s.report;
      char line[512];
      std::snprintf(line, sizeof line, "%-35s %9lld %8lld  %-8s %9.3f %9.0f %12.1f %10.3f\n", label.c_str(),
                    static_cast<long long>(rig.num_vertices()), static_cast<long long>(K), jumps ? "jumps/4" : "smooth",
                    r.seconds, r.seconds > 0 ? double(r.frames) / r.seconds : 0.0, r.mean_iterations, r.residual_percent);
      out << line << std::flush;
    }
  }
  // End-to-end rows (`predict --rig`: speech -> model -> retarget -> solve) belong after
  // this table; they need the model and are added by the command that runs them.
}

}  // namespace codetalker::rig
