// The other meshes of a scene moved with its head (include/codetalker/retarget/scene_motion.h).
#include "codetalker/retarget/scene_motion.h"

#include <Eigen/Geometry>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <numeric>
#include <unordered_map>

#include "codetalker/io/error.h"
#include "codetalker/retarget.h"
#include "geometry/align.h"

namespace codetalker::retarget {

const char* follow_name(Follow f) {
  switch (f) {
    case Follow::Head: return "head";
    case Follow::Skull: return "skull";
    case Follow::Jaw: return "jaw";
  }
  return "?";
}

void RigidMotion::apply(const float* in, int64_t n, float* out) const {
  const double* r = rotation;
  for (int64_t i = 0; i < n; ++i) {
    const double x = in[3 * i], y = in[3 * i + 1], z = in[3 * i + 2];
    for (int k = 0; k < 3; ++k)
      out[3 * i + k] = static_cast<float>(r[3 * k] * x + r[3 * k + 1] * y + r[3 * k + 2] * z + translation[k]);
  }
}

std::vector<int32_t> connected_pieces(const std::vector<float>& positions, const std::vector<int32_t>& triangles, int32_t* count) {
  const int64_t V = static_cast<int64_t>(positions.size() / 3);
  std::vector<int32_t> parent(static_cast<size_t>(V));
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int32_t x) {
    while (parent[size_t(x)] != x) x = parent[size_t(x)] = parent[size_t(parent[size_t(x)])];
    return x;
  };
  auto join = [&](int32_t a, int32_t b) { parent[size_t(find(a))] = find(b); };
  for (size_t i = 0; i + 2 < triangles.size(); i += 3) {
    join(triangles[i], triangles[i + 1]);
    join(triangles[i], triangles[i + 2]);
  }
  struct Key {
    float x, y, z;
    bool operator==(const Key& o) const { return std::memcmp(this, &o, sizeof(Key)) == 0; }
  };
  struct Hash {
    size_t operator()(const Key& k) const {
      uint32_t b[3];
      std::memcpy(b, &k, sizeof b);
      return (size_t(b[0]) * 73856093u) ^ (size_t(b[1]) * 19349663u) ^ (size_t(b[2]) * 83492791u);
    }
  };
  std::unordered_map<Key, int32_t, Hash> seen;
  for (int64_t v = 0; v < V; ++v) {
    const Key k{positions[size_t(3 * v)] + 0.0f, positions[size_t(3 * v + 1)] + 0.0f, positions[size_t(3 * v + 2)] + 0.0f};
    auto [it, inserted] = seen.emplace(k, int32_t(v));
    if (!inserted) join(int32_t(v), it->second);
  }
  std::vector<int32_t> label(size_t(V), -1), id(size_t(V), -1);
  int32_t n = 0;
  for (int64_t v = 0; v < V; ++v) {
    const int32_t r = find(int32_t(v));
    if (id[size_t(r)] < 0) id[size_t(r)] = n++;
    label[size_t(v)] = id[size_t(r)];
  }
  *count = n;
  return label;
}

int32_t largest_piece(const std::vector<int32_t>& piece, int32_t count, std::vector<int64_t>* sizes) {
  std::vector<int64_t> size(static_cast<size_t>(std::max(count, 1)), 0);
  for (int32_t p : piece) ++size[static_cast<size_t>(p)];
  const auto largest = static_cast<int32_t>(std::max_element(size.begin(), size.end()) - size.begin());
  if (sizes) *sizes = std::move(size);
  return largest;
}

SceneMotionOptions scene_motion_directions(const Fit& fit) {
  SceneMotionOptions o;
  for (int k = 0; k < 3; ++k) {
    o.up[k] = fit.rotation[3 * k + 1];     // R · (0, 1, 0)
    o.front[k] = fit.rotation[3 * k + 2];  // R · (0, 0, 1)
  }
  return o;
}

SceneMotionOptions scene_motion_options(const Fit& fit) {
  SceneMotionOptions o = scene_motion_directions(fit);
  o.not_anchors = inside_pieces(fit);
  return o;
}

namespace {

using Vec = Eigen::Vector3d;

Vec point(const std::vector<float>& v, size_t i) {
  return Vec(double(v[3 * i]), double(v[3 * i + 1]), double(v[3 * i + 2]));
}

bool contains(const std::string& lower, std::initializer_list<const char*> words) {
  for (const char* w : words)
    if (lower.find(w) != std::string::npos) return true;
  return false;
}

// How a mesh moves, by its name: Skull or Jaw, or Head (= "split it into pieces by the lip line").
enum class NameRole { Skull, Jaw, Split };
NameRole role_by_name(const std::string& name) {
  std::string n = name;
  for (char& c : n) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (contains(n, {"eye", "hair", "brow", "lash", "cornea", "iris", "pupil", "scalp"})) return NameRole::Skull;
  if (contains(n, {"tongue", "mandib"})) return NameRole::Jaw;
  if (contains(n, {"teeth", "tooth", "teef", "gum", "mouth", "jaw", "dent"})) {
    if (contains(n, {"lower", "bottom", "_low", "_bot", "lwr"})) return NameRole::Jaw;
    if (contains(n, {"upper", "top", "_up", "upr", "maxil"})) return NameRole::Skull;
    if (n.find("jaw") != std::string::npos) return NameRole::Jaw;
    return NameRole::Split;
  }
  return NameRole::Skull;
}

// The lip line's height: on the head's front profile along the midline of the mouth meshes
// (the head's surface cut by the plane side = their centre; per height bin, the frontmost
// point in front of those meshes; an empty bin is a gap between open lips), the notches
// (local minima, or runs of empty bins) at least half as deep as the deepest (depth: how
// far the profile rises on its lower side to both sides), the one nearest the middle of the
// mouth meshes' height (the lips meet at the teeth, not at the chin's or the nose's notch).
// Without a notch: that middle.
double lip_line(const io::SceneMesh& head, const Vec& up, const Vec& front, const Vec& side, double s_lo,
                double s_hi, double m_lo, double m_hi, double f_hi) {
  const double centre = 0.5 * (s_lo + s_hi);
  const double middle = 0.5 * (m_lo + m_hi), span = std::max(m_hi - m_lo, 1e-6);
  const double w_lo = m_lo - 0.5 * span, w_hi = m_hi + 0.5 * span;
  constexpr int kBins = 24;
  const double none = -std::numeric_limits<double>::infinity(), bin = (w_hi - w_lo) / kBins;
  std::vector<double> profile(kBins, none);
  auto put = [&](double h, double f) {
    if (h < w_lo || h >= w_hi || f <= f_hi) return;
    double& p = profile[size_t(std::min(kBins - 1, int((h - w_lo) / bin)))];
    p = std::max(p, f);
  };
  const std::vector<float>& rest = head.positions;
  for (size_t t = 0; t + 2 < head.triangles.size(); t += 3) {
    Vec q[3];
    double d[3];
    for (int k = 0; k < 3; ++k) q[k] = point(rest, size_t(head.triangles[t + size_t(k)])), d[k] = q[k].dot(side) - centre;
    Vec cut[2];
    int n = 0;
    for (int k = 0; k < 3 && n < 2; ++k) {
      const int j = (k + 1) % 3;
      if ((d[k] >= 0) != (d[j] >= 0)) cut[n++] = q[k] + (q[j] - q[k]) * (d[k] / (d[k] - d[j]));
    }
    if (n < 2) continue;
    // The segment's points at every bin centre it spans, and its ends.
    const double h0 = cut[0].dot(up), h1 = cut[1].dot(up), f0 = cut[0].dot(front), f1 = cut[1].dot(front);
    put(h0, f0), put(h1, f1);
    const double lo = std::min(h0, h1), hi = std::max(h0, h1);
    for (double c = w_lo + (std::floor((lo - w_lo) / bin) + 0.5) * bin; c < hi; c += bin)
      if (c > lo) put(c, f0 + (f1 - f0) * (c - h0) / (h1 - h0));
  }
  double lowest = std::numeric_limits<double>::infinity();
  for (double v : profile)
    if (v != none) lowest = std::min(lowest, v);
  struct Notch { double height, depth; };
  std::vector<Notch> notches;
  for (int first = 1; first < kBins - 1;) {
    int last = first;
    while (last + 1 < kBins && profile[size_t(last + 1)] == profile[size_t(first)]) ++last;
    const double v = profile[size_t(first)];
    if (last < kBins - 1 && v < profile[size_t(first - 1)] && v < profile[size_t(last + 1)]) {
      const double left = *std::max_element(profile.begin(), profile.begin() + first);
      const double right = *std::max_element(profile.begin() + last + 1, profile.end());
      const double depth = std::min(left, right) - (v == none ? lowest : v);
      if (std::isfinite(depth)) notches.push_back({w_lo + (0.5 * (first + last) + 0.5) * (w_hi - w_lo) / kBins, depth});
    }
    first = last + 1;
  }
  double deepest = 0;
  for (const Notch& n : notches) deepest = std::max(deepest, n.depth);
  double best = middle, distance = std::numeric_limits<double>::infinity();
  for (const Notch& n : notches)
    if (n.depth > 0 && n.depth >= 0.5 * deepest && std::abs(n.height - middle) < distance)
      best = n.height, distance = std::abs(n.height - middle);
  return best;
}

}  // namespace

SceneMotion::SceneMotion(const io::Scene& scene, size_t head, std::vector<float> head_rest,
                         const SceneMotionOptions& options)
    : head_(head), lip_height_(std::numeric_limits<double>::quiet_NaN()) {
  if (head >= scene.meshes.size())
    throw Error(scene.path + ": head mesh " + std::to_string(head) + " out of range for " +
                std::to_string(scene.meshes.size()) + " meshes");
  if (head_rest.empty() || head_rest.size() % 3 != 0)
    throw Error(scene.path + ": the head's rest vertices are " + std::to_string(head_rest.size()) + " floats, not V*3");
  // The head's frame: up, front, side (orthonormal).
  Vec up(options.up[0], options.up[1], options.up[2]), front(options.front[0], options.front[1], options.front[2]);
  if (!(up.norm() > 0)) up = Vec(0, 1, 0);
  up.normalize();
  front -= front.dot(up) * up;
  if (!(front.norm() > 1e-9)) front = up.unitOrthogonal();
  front.normalize();
  const Vec side = up.cross(front);

  const size_t M = scene.meshes.size();
  names_.resize(M);
  rest_.resize(M);
  follow_.resize(M);
  notes_.resize(M);
  std::vector<NameRole> roles(M, NameRole::Skull);
  for (size_t m = 0; m < M; ++m) {
    names_[m] = scene.meshes[m].name;
    if (m == head) continue;
    rest_[m] = scene.meshes[m].positions;
    roles[m] = role_by_name(names_[m]);
  }
  rest_[head] = std::move(head_rest);
  follow_[head].assign(rest_[head].size() / 3, Follow::Head);
  const std::vector<float>& hr = rest_[head];
  const size_t Vh = hr.size() / 3;
  std::vector<bool> anchor(Vh, true);
  for (int32_t j : options.not_anchors)
    if (j >= 0 && static_cast<size_t>(j) < Vh) anchor[static_cast<size_t>(j)] = false;

  // The head's extent along up, and its diagonal (for the robust fits' scale).
  double h_lo = std::numeric_limits<double>::infinity(), h_hi = -h_lo;
  Vec lo = Vec::Constant(h_lo), hi = Vec::Constant(h_hi);
  for (size_t i = 0; i < Vh; ++i) {
    const Vec p = point(hr, i);
    h_lo = std::min(h_lo, p.dot(up)), h_hi = std::max(h_hi, p.dot(up));
    lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  }
  robust_scale_ = 0.003 * (hi - lo).norm();

  // The lip line, in front of and around the meshes that need it (split or jaw by name).
  double s_lo = std::numeric_limits<double>::infinity(), s_hi = -s_lo, m_lo = s_lo, m_hi = -s_lo, f_hi = -s_lo;
  bool mouth = false;
  for (size_t m = 0; m < M; ++m) {
    if (m == head || roles[m] == NameRole::Skull) continue;
    for (size_t i = 0; i < rest_[m].size() / 3; ++i) {
      const Vec p = point(rest_[m], i);
      s_lo = std::min(s_lo, p.dot(side)), s_hi = std::max(s_hi, p.dot(side));
      m_lo = std::min(m_lo, p.dot(up)), m_hi = std::max(m_hi, p.dot(up));
      f_hi = std::max(f_hi, p.dot(front));
      mouth = true;
    }
  }
  // The lip line from the scene's own head (the surface a cut head_rest shares).
  if (mouth) lip_height_ = lip_line(scene.meshes[head], up, front, side, s_lo, s_hi, m_lo, m_hi, f_hi);

  // What each vertex follows.
  Vec jaw_centre = Vec::Zero();
  Vec j_lo = Vec::Constant(std::numeric_limits<double>::infinity()), j_hi = -j_lo;
  int64_t jaw_vertices = 0;
  for (size_t m = 0; m < M; ++m) {
    if (m == head) continue;
    const size_t V = rest_[m].size() / 3;
    std::vector<Follow>& f = follow_[m];
    char note[160];
    if (roles[m] == NameRole::Split) {
      int32_t count = 0;
      const std::vector<int32_t> label = connected_pieces(scene.meshes[m].positions, scene.meshes[m].triangles, &count);
      std::vector<double> top(size_t(count), -std::numeric_limits<double>::infinity()), bottom(size_t(count), -top[0]);
      for (size_t i = 0; i < V; ++i) {
        const double h = point(rest_[m], i).dot(up);
        top[size_t(label[i])] = std::max(top[size_t(label[i])], h);
        bottom[size_t(label[i])] = std::min(bottom[size_t(label[i])], h);
      }
      int32_t below = 0;
      std::vector<bool> lower(static_cast<size_t>(count));
      for (int32_t p = 0; p < count; ++p) below += (lower[size_t(p)] = 0.5 * (top[size_t(p)] + bottom[size_t(p)]) < lip_height_);
      f.resize(V);
      for (size_t i = 0; i < V; ++i) f[i] = lower[size_t(label[i])] ? Follow::Jaw : Follow::Skull;
      std::snprintf(note, sizeof note, "%d of %d pieces below the lip line", int(below), int(count));
    } else {
      f.assign(V, roles[m] == NameRole::Jaw ? Follow::Jaw : Follow::Skull);
      std::snprintf(note, sizeof note, "by its name");
    }
    notes_[m] = note;
    for (size_t i = 0; i < V; ++i)
      if (f[i] == Follow::Jaw) {
        const Vec p = point(rest_[m], i);
        jaw_centre += p, j_lo = j_lo.cwiseMin(p), j_hi = j_hi.cwiseMax(p), ++jaw_vertices;
      }
  }

  // Anchors. The skull: the head's upper part, from 40 % of the way from the lip line to the
  // top (without a mouth mesh: its upper half), away from what the jaw and the lips pull.
  // The jaw: head vertices below the lip line within the jaw pieces' size of their centre,
  // weighted down with the distance.
  const double margin = 0.02 * (h_hi - h_lo);
  const double skull_from = std::isnan(lip_height_) ? 0.5 * (h_lo + h_hi) : lip_height_ + 0.4 * (h_hi - lip_height_);
  for (size_t i = 0; i < Vh; ++i) {
    const double h = point(hr, i).dot(up);
    if (h >= skull_from && anchor[i]) {
      skull_.index.push_back(int32_t(i));
      skull_.weight.push_back(1.0);
    }
  }
  if (skull_.index.size() < 3) {  // a degenerate head: every vertex
    skull_.index.resize(Vh);
    std::iota(skull_.index.begin(), skull_.index.end(), 0);
    skull_.weight.assign(Vh, 1.0);
  }
  if (jaw_vertices > 0) {
    jaw_centre /= double(jaw_vertices);
    const double radius = std::max((j_hi - j_lo).norm(), 10 * robust_scale_);
    for (size_t i = 0; i < Vh; ++i) {
      const Vec p = point(hr, i);
      const double d = (p - jaw_centre).norm() / radius;
      if (p.dot(up) < lip_height_ - margin && d < 1 && anchor[i]) {
        jaw_.index.push_back(int32_t(i));
        jaw_.weight.push_back((1 - d * d) * (1 - d * d));
      }
    }
    if (jaw_.index.size() < 3) {  // nothing of the head below the lip near the jaw: it follows the skull
      jaw_ = Anchors{};
      for (size_t m = 0; m < M; ++m)
        if (m != head) std::replace(follow_[m].begin(), follow_[m].end(), Follow::Jaw, Follow::Skull);
    }
  }
}

size_t SceneMotion::num_meshes() const { return rest_.size(); }
size_t SceneMotion::head() const { return head_; }
int64_t SceneMotion::head_vertices() const { return int64_t(rest_[head_].size() / 3); }
const std::vector<Follow>& SceneMotion::follow(size_t mesh) const { return follow_.at(mesh); }
bool SceneMotion::has_jaw() const { return !jaw_.index.empty(); }
double SceneMotion::lip_height() const { return lip_height_; }
const std::vector<float>& SceneMotion::rest(size_t mesh) const { return rest_.at(mesh); }

std::string SceneMotion::describe() const {
  std::string out;
  for (size_t m = 0; m < rest_.size(); ++m) {
    const size_t V = rest_[m].size() / 3;
    char line[320];
    if (m == head_) {
      std::snprintf(line, sizeof line, "  %s: %zu vertices, the animated head\n", names_[m].c_str(), V);
    } else {
      const auto jaw = size_t(std::count(follow_[m].begin(), follow_[m].end(), Follow::Jaw));
      std::snprintf(line, sizeof line, "  %s: %zu vertices, %zu follow the skull, %zu the jaw (%s)\n", names_[m].c_str(), V,
                    V - jaw, jaw, notes_[m].c_str());
    }
    out += line;
  }
  return out;
}

// A rigid motion fitted to the anchors' rest and current positions, iteratively reweighted
// from the rest pose (Cauchy weights at robust_scale_): parts that move on their own (brows on
// the forehead, a lower lip that rolls) lose their pull on the bone they sit on.
RigidMotion SceneMotion::fit_rigid(const Anchors& a, const float* head_frame) const {
  const std::vector<float>& hr = rest_[head_];
  geometry::Points src(a.index.size()), dst(a.index.size());
  for (size_t i = 0; i < a.index.size(); ++i) {
    const auto v = size_t(a.index[i]);
    src[i] = point(hr, v);
    dst[i] = Vec(double(head_frame[3 * v]), double(head_frame[3 * v + 1]), double(head_frame[3 * v + 2]));
  }
  // From the rest pose (no motion): what moves least pulls most from the first step on.
  geometry::Similarity s;
  std::vector<double> w = a.weight;
  const double c2 = robust_scale_ * robust_scale_;
  for (int iteration = 0; iteration < 6 && c2 > 0; ++iteration) {
    for (size_t i = 0; i < src.size(); ++i) w[i] = a.weight[i] / (1 + (s.apply(src[i]) - dst[i]).squaredNorm() / c2);
    s = geometry::fit_similarity(src, dst, &w, false);
  }
  if (!(c2 > 0)) s = geometry::fit_similarity(src, dst, &w, false);
  RigidMotion r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r.rotation[3 * i + j] = s.rotation(i, j);
    r.translation[i] = s.translation[i];
  }
  return r;
}

void SceneMotion::rigid_motions(const float* head_frame, RigidMotion* skull, RigidMotion* jaw) const {
  const RigidMotion s = fit_rigid(skull_, head_frame);
  if (skull) *skull = s;
  if (jaw) *jaw = has_jaw() ? fit_rigid(jaw_, head_frame) : s;
}

void SceneMotion::pose(const float* head_frame, std::vector<std::vector<float>>& meshes) const {
  RigidMotion skull, jaw;
  rigid_motions(head_frame, &skull, &jaw);
  meshes.resize(rest_.size());
  for (size_t m = 0; m < rest_.size(); ++m) {
    const std::vector<float>& r = rest_[m];
    std::vector<float>& out = meshes[m];
    out.resize(r.size());
    if (m == head_) {
      std::copy(head_frame, head_frame + r.size(), out.begin());
      continue;
    }
    for (size_t i = 0; i < r.size() / 3; ++i) (follow_[m][i] == Follow::Jaw ? jaw : skull).apply(&r[3 * i], 1, &out[3 * i]);
  }
}

std::vector<std::vector<float>> SceneMotion::animate(const float* head_frames, int64_t num_frames) const {
  std::vector<std::vector<float>> clip(rest_.size());
  for (size_t m = 0; m < rest_.size(); ++m) clip[m].resize(size_t(num_frames) * rest_[m].size());
  std::vector<std::vector<float>> frame;
  const size_t head_floats = rest_[head_].size();
  for (int64_t t = 0; t < num_frames; ++t) {
    pose(head_frames + size_t(t) * head_floats, frame);
    for (size_t m = 0; m < rest_.size(); ++m) std::copy(frame[m].begin(), frame[m].end(), clip[m].begin() + t * int64_t(frame[m].size()));
  }
  return clip;
}

}  // namespace codetalker::retarget
