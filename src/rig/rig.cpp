#include "codetalker/rig.h"

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>

#include "box_qp.h"
#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"

namespace codetalker::rig {

namespace {

using MatrixXfC = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor>;
constexpr int64_t kChunk = 256;  // frames projected per matrix product

}  // namespace

Blendshapes blendshapes_of(const io::Scene& scene, size_t mesh) {
  const io::SceneMesh& m = scene.meshes.at(mesh);
  if (m.targets.empty()) {
    const bool none = std::all_of(scene.meshes.begin(), scene.meshes.end(), [](const io::SceneMesh& x) { return x.targets.empty(); });
    throw FormatError(scene.path, none ? "no morph targets (blendshapes) in any of its meshes:\n" + io::describe_scene(scene)
                                       : "mesh \"" + m.name + "\" has no morph targets (blendshapes); it has:\n" +
                                             io::describe_scene(scene));
  }
  Blendshapes shapes;
  shapes.source = scene.path;
  shapes.mesh = m.name;
  shapes.base = m.positions;
  shapes.triangles = m.triangles;
  for (const io::MorphTarget& t : m.targets) {
    shapes.names.push_back(t.name);
    shapes.deltas.push_back(t.deltas);
  }
  return shapes;
}

Blendshapes load_blendshapes(const std::string& path, const std::string& mesh_spec) {
  const io::Scene scene = io::read_scene(path);
  return blendshapes_of(scene, io::pick_scene_mesh(scene, mesh_spec));
}

struct Rig::Impl {
  Blendshapes shapes;
  SolveOptions options;
  int64_t width = 0;               // V*3
  std::vector<Eigen::Index> active; // targets with non-zero deltas
  std::vector<std::string> inactive;
  MatrixXfC D;                     // width x A, the active targets' deltas
  Eigen::VectorXd size;            // A: |delta_k|^2 / scale
  double scale = 1;                // mean |delta_k|^2 (keeps H near unit size)
  Eigen::MatrixXd H_first, H_next; // D'D / scale (+ the smoothness, after the first frame)

  // The weights of one frame from its projection D'(x - base) (A values), given the previous
  // frame's weights (A values; null for the first frame). Returns the iterations taken.
  int solve_frame(const Eigen::VectorXf& projection, const Eigen::VectorXd* previous, Eigen::VectorXd& w) const {
    Eigen::VectorXd b = projection.cast<double>() / scale - options.sparsity * size;
    if (previous) b += options.smooth * size.cwiseProduct(*previous);
    if (previous) w = *previous;
    else if (w.size() != b.size()) w = Eigen::VectorXd::Zero(b.size());
    BoxQpOptions o;
    o.max_iterations = options.max_iterations;
    o.tolerance = options.tolerance;
    return solve_box_qp(previous ? H_next : H_first, b, w, o);
  }
};

Rig::Rig(Blendshapes shapes, SolveOptions options) {
  auto impl = std::make_shared<Impl>();
  const std::string& name = shapes.source.empty() ? std::string("rig") : shapes.source;
  if (shapes.deltas.empty()) throw FormatError(name, "the rig has no morph targets");
  if (shapes.base.empty() || shapes.base.size() % 3 != 0)
    throw FormatError(name, "the rig's base mesh has " + std::to_string(shapes.base.size()) + " coordinates, not V*3");
  if (shapes.names.size() != shapes.deltas.size()) shapes.names.resize(shapes.deltas.size());
  for (size_t k = 0; k < shapes.names.size(); ++k)
    if (shapes.names[k].empty()) shapes.names[k] = "target_" + std::to_string(k);
  if (!(options.smooth >= 0) || !(options.sparsity >= 0) || options.max_iterations < 1 || !(options.tolerance > 0))
    throw Error("rig solve: smoothness and sparsity must be >= 0, iterations >= 1, tolerance > 0");
  impl->width = static_cast<int64_t>(shapes.base.size());
  for (float v : shapes.base)
    if (!std::isfinite(v)) throw FormatError(name, "the base mesh has a non-finite coordinate");
  std::vector<double> energy(shapes.deltas.size(), 0.0);
  double max_energy = 0;
  for (size_t k = 0; k < shapes.deltas.size(); ++k) {
    const auto& d = shapes.deltas[k];
    if (static_cast<int64_t>(d.size()) != impl->width)
      throw FormatError(name, "morph target \"" + shapes.names[k] + "\" has " + std::to_string(d.size()) +
                                  " coordinates, the base mesh " + std::to_string(impl->width));
    for (float v : d) {
      if (!std::isfinite(v)) throw FormatError(name, "morph target \"" + shapes.names[k] + "\" has a non-finite delta");
      energy[k] += double(v) * v;
    }
    max_energy = std::max(max_energy, energy[k]);
  }
  // "All zero" up to the precision the file stored them in (16-bit quantized deltas round to 0).
  for (size_t k = 0; k < energy.size(); ++k) {
    if (energy[k] > 1e-12 * max_energy) impl->active.push_back(static_cast<Eigen::Index>(k));
    else impl->inactive.push_back(shapes.names[k]);
  }
  if (impl->active.empty()) throw FormatError(name, "every morph target of the rig has all-zero deltas");
  const auto A = static_cast<Eigen::Index>(impl->active.size());
  impl->D.resize(impl->width, A);
  double sum = 0;
  for (Eigen::Index a = 0; a < A; ++a) {
    const auto& d = shapes.deltas[static_cast<size_t>(impl->active[a])];
    impl->D.col(a) = Eigen::Map<const Eigen::VectorXf>(d.data(), impl->width);
    sum += energy[static_cast<size_t>(impl->active[a])];
  }
  impl->scale = sum / double(A);
  const Eigen::MatrixXd Dd = impl->D.cast<double>();
  Eigen::MatrixXd G = (Dd.transpose() * Dd) / impl->scale;
  impl->size = G.diagonal();
  // A tiny ridge keeps duplicated targets solvable; far below anything the data can tell apart.
  G.diagonal() += 1e-9 * impl->size;
  impl->H_first = G;
  impl->H_next = G;
  impl->H_next.diagonal() += options.smooth * impl->size;
  impl->shapes = std::move(shapes);
  impl->options = options;
  impl_ = std::move(impl);
}

Rig Rig::load(const std::string& path, const std::string& mesh, SolveOptions options) {
  return Rig(load_blendshapes(path, mesh), options);
}

int64_t Rig::num_vertices() const { return impl_->width / 3; }
int64_t Rig::num_targets() const { return static_cast<int64_t>(impl_->shapes.names.size()); }
const std::vector<std::string>& Rig::names() const { return impl_->shapes.names; }
const std::vector<std::string>& Rig::inactive() const { return impl_->inactive; }
const Blendshapes& Rig::shapes() const { return impl_->shapes; }
const SolveOptions& Rig::options() const { return impl_->options; }

Solution Rig::solve(const float* frames, int64_t num_frames, int64_t width, const std::string& name) const {
  const auto t0 = std::chrono::steady_clock::now();
  const Impl& r = *impl_;
  if (width != r.width)
    throw FormatError(name, "frames have " + std::to_string(width) + " values (" + std::to_string(width / 3) +
                                " vertices), the rig's mesh has " + std::to_string(r.width / 3) + " vertices (" +
                                std::to_string(r.width) + " values)");
  if (num_frames <= 0) throw FormatError(name, "no frames to solve");
  for (int64_t i = 0; i < num_frames * width; ++i)
    if (!std::isfinite(frames[i]))
      throw FormatError(name, "frame " + std::to_string(i / width) + " has a NaN or infinite value");

  const auto A = static_cast<Eigen::Index>(r.active.size());
  const int64_t K = num_targets();
  Solution out;
  out.names = r.shapes.names;
  out.num_frames = num_frames;
  out.weights.assign(static_cast<size_t>(num_frames * K), 0.f);
  const Eigen::Map<const Eigen::VectorXf> base(r.shapes.base.data(), r.width);
  Eigen::VectorXd w = Eigen::VectorXd::Zero(A), previous;
  double residual2 = 0, motion2 = 0, max_error2 = 0;
  int64_t iterations = 0, at_zero = 0, at_one = 0;
  MatrixXfC motion, Wc, rest;
  for (int64_t start = 0; start < num_frames; start += kChunk) {
    const int64_t n = std::min(kChunk, num_frames - start);
    // Frames are row-major (T, V*3): column-major (V*3, T) without a copy.
    const Eigen::Map<const MatrixXfC> X(frames + start * width, width, n);
    motion = X.colwise() - base;
    const MatrixXfC projection = r.D.transpose() * motion;
    Wc.resize(A, n);
    for (int64_t c = 0; c < n; ++c) {
      iterations += r.solve_frame(projection.col(c), start + c == 0 ? nullptr : &previous, w);
      previous = w;
      Wc.col(c) = w.cast<float>();
      float* row = out.weights.data() + (start + c) * K;
      for (Eigen::Index a = 0; a < A; ++a) {
        row[r.active[a]] = static_cast<float>(w[a]);
        at_zero += w[a] <= 0;
        at_one += w[a] >= 1;
      }
    }
    motion2 += motion.cast<double>().squaredNorm();
    rest = motion - r.D * Wc;
    residual2 += rest.cast<double>().squaredNorm();
    for (int64_t c = 0; c < n; ++c)
      for (int64_t v = 0; v < width; v += 3)
        max_error2 = std::max(max_error2, double(rest.col(c).segment<3>(v).squaredNorm()));
  }
  SolveReport& rep = out.report;
  rep.frames = num_frames;
  rep.targets = K;
  rep.residual_percent = motion2 > 0 ? 100.0 * std::sqrt(residual2 / motion2) : 0.0;
  rep.max_vertex_error = std::sqrt(max_error2);
  rep.motion_rms = std::sqrt(motion2 / double(num_frames * (width / 3)));
  const double cells = double(num_frames) * double(A);
  rep.at_zero_percent = 100.0 * double(at_zero) / cells;
  rep.at_one_percent = 100.0 * double(at_one) / cells;
  rep.mean_iterations = double(iterations) / double(num_frames);
  rep.inactive = r.inactive;
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

std::vector<float> Rig::solve_next(const float* frame) {
  const Impl& r = *impl_;
  for (int64_t i = 0; i < r.width; ++i)
    if (!std::isfinite(frame[i])) throw Error("rig solve: the frame has a NaN or infinite value");
  const Eigen::Map<const Eigen::VectorXf> x(frame, r.width), base(r.shapes.base.data(), r.width);
  const Eigen::VectorXf motion = x - base;
  const Eigen::VectorXf projection = r.D.transpose() * motion;
  Eigen::VectorXd w, previous;
  const bool first = previous_.empty();
  if (!first) previous = Eigen::Map<const Eigen::VectorXd>(previous_.data(), static_cast<Eigen::Index>(previous_.size()));
  r.solve_frame(projection, first ? nullptr : &previous, w);
  previous_.assign(w.data(), w.data() + w.size());
  std::vector<float> out(static_cast<size_t>(num_targets()), 0.f);
  for (Eigen::Index a = 0; a < w.size(); ++a) out[static_cast<size_t>(r.active[a])] = static_cast<float>(w[a]);
  return out;
}

void Rig::reset() { previous_.clear(); }

std::vector<float> Rig::pose(const float* weights) const {
  const Impl& r = *impl_;
  std::vector<float> out(r.shapes.base);
  for (size_t k = 0; k < r.shapes.deltas.size(); ++k) {
    const float wk = weights[k];
    if (wk == 0) continue;
    const auto& d = r.shapes.deltas[k];
    for (size_t i = 0; i < out.size(); ++i) out[i] += wk * d[i];
  }
  return out;
}

}  // namespace codetalker::rig
