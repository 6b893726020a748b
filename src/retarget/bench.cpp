// `codetalker bench --retarget` (include/codetalker/retarget/bench.h).
#include "codetalker/retarget/bench.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <random>

#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"

namespace codetalker::retarget {

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string base_name(const std::string& path) {
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

// The source ×100, turned a quarter turn about y, offset: a target always at hand.
io::Mesh turned(const io::Mesh& m) {
  io::Mesh t = m;
  for (size_t i = 0; i < t.vertices.size(); i += 3) {
    const float x = m.vertices[i], y = m.vertices[i + 1], z = m.vertices[i + 2];
    t.vertices[i] = 100 * z + 5, t.vertices[i + 1] = 100 * y - 3, t.vertices[i + 2] = -100 * x + 7;
  }
  return t;
}

// A fit whose target is `n` points on the source's triangles (random triangle and
// barycentric weights, fixed seed), all moving: the operator `apply` uses, of that size.
Fit surface_points_fit(const io::Mesh& source, int64_t n) {
  Fit f;
  f.source = identity_of(source);
  f.source_rest = source.vertices;
  std::mt19937 rng(7);
  std::uniform_int_distribution<size_t> tri(0, source.faces.size() / 3 - 1);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  for (int64_t j = 0; j < n; ++j) {
    const size_t t = tri(rng);
    float a = u(rng), b = u(rng);
    if (a + b > 1) a = 1 - a, b = 1 - b;
    const float w[3] = {1 - a - b, a, b};
    for (int k = 0; k < 3; ++k) {
      f.corner.push_back(source.faces[3 * t + size_t(k)]);
      f.bary.push_back(w[k]);
    }
    for (int c = 0; c < 3; ++c) {
      float p = 0;
      for (int k = 0; k < 3; ++k) p += w[k] * source.vertices[3 * size_t(source.faces[3 * t + size_t(k)]) + size_t(c)];
      f.target_rest.push_back(p);
    }
    f.offset.push_back(0);
    f.weight.push_back(1);
  }
  f.target.vertices = n;
  return f;
}

}  // namespace

void run_bench(const BenchOptions& o, std::ostream& out) {
  const io::Scene source_scene = io::read_scene(o.source);
  const io::Mesh source = source_scene.meshes[io::pick_scene_mesh(source_scene, "")].as_mesh();
  char line[512];
  std::snprintf(line, sizeof line, "retarget fit: %s (%lld vertices) onto each target (wall and process CPU seconds)\n",
                o.source.c_str(), static_cast<long long>(source.num_vertices()));
  out << line
      << "target                              vertices    wall_s   cpu_s  align_s  register_s  face_mean%  face_p95%\n";
  std::vector<std::string> targets = o.targets;
  if (targets.empty()) targets.push_back("");
  for (const std::string& path : targets) {
    io::Mesh target;
    std::string label, mesh_name;
    if (path.empty()) {
      target = turned(source);
      label = base_name(o.source) + " x100 turned";
      mesh_name = "turned";
    } else {
      const io::Scene scene = io::read_scene(path);
      const io::SceneMesh& m = scene.meshes[io::pick_scene_mesh(scene, "")];
      target = m.as_mesh();
      label = scene.meshes.size() > 1 ? base_name(path) + " " + m.name : base_name(path);
      mesh_name = m.name;
    }
    FitOptions options;
    options.quiet = true;
    options.force = true;  // a bench times the fit whatever it finds
    const std::clock_t c0 = std::clock();
    const auto t0 = std::chrono::steady_clock::now();
    const Fit f = fit(source, o.source, target, path.empty() ? label : path, mesh_name, options);
    const double wall = seconds_since(t0), cpu = double(std::clock() - c0) / CLOCKS_PER_SEC;
    std::snprintf(line, sizeof line, "%-34s %9lld %9.2f %7.2f %8.2f %11.2f %11.2f %10.2f\n", label.c_str(),
                  static_cast<long long>(target.num_vertices()), wall, cpu, f.report.align_seconds,
                  f.report.register_seconds, f.report.face.mean, f.report.face.p95);
    out << line << std::flush;
  }

  out << "\nretarget apply: the sparse operator, one thread (Retarget::apply_frame), a source motion per frame\n"
      << "target                              vertices    frames   seconds  frames/s\n";
  const Retarget rt(surface_points_fit(source, o.apply_vertices));
  const size_t ns = source.vertices.size();
  constexpr int64_t kDistinct = 64;  // distinct source frames, made before the clock starts
  std::vector<float> frames(size_t(kDistinct) * ns), result(size_t(3 * o.apply_vertices));
  for (int64_t t = 0; t < kDistinct; ++t)
    for (size_t i = 0; i < ns; ++i) frames[size_t(t) * ns + i] = source.vertices[i] + 1e-3f * std::sin(0.1f * float(t) + float(i));
  double checksum = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int64_t t = 0; t < o.apply_frames; ++t) {
    rt.apply_frame(frames.data() + size_t(t % kDistinct) * ns, result.data());
    checksum += result[size_t(t) % result.size()];
  }
  const double s = seconds_since(t0);
  std::snprintf(line, sizeof line, "%-34s %9lld %9lld %9.3f %9.0f\n",
                ("points on " + base_name(o.source)).c_str(), static_cast<long long>(o.apply_vertices),
                static_cast<long long>(o.apply_frames), s, s > 0 ? double(o.apply_frames) / s : 0.0);
  out << line << (std::isfinite(checksum) ? "" : "(non-finite result)\n") << std::flush;
}

}  // namespace codetalker::retarget
