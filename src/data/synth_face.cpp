// A procedurally generated face: a curved front-of-head sheet in face
// coordinates (u across, t up, both in [-1, 1]) with nose, eye sockets, brow
// ridge, lips and chin; a mouth slit (duplicated seam vertices) that the jaw
// opens; and one displacement field per motion channel.
#include <algorithm>
#include <cmath>

#include "codetalker/data/synth.h"
#include "codetalker/io/error.h"
#include "synth_random.h"

namespace codetalker::data::synth {

namespace {

constexpr int kCols = 41;      // columns across the face
constexpr int kUpperRows = 24; // quads from the forehead down to the mouth line
constexpr int kLowerRows = 12; // quads from the mouth line down to the chin
constexpr double kMouthT = -0.42;   // mouth line in t
constexpr double kMouthHalf = 0.30; // mouth half width in u
constexpr double kJawRadians = 0.18;  // jaw rotation for channel weight 1

double gauss(double x) { return std::exp(-x * x); }
double smoothstep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3 - 2 * t);
}

double column_u(int c) {
  const double s = -1.0 + 2.0 * c / (kCols - 1);
  return s * (0.55 + 0.45 * s * s);  // denser near the centre
}
double upper_t(int r) {
  const double a = static_cast<double>(r) / kUpperRows;
  return 1.0 - (1.0 - kMouthT) * a * (1.3 - 0.3 * a);  // denser near the mouth
}
double lower_t(int r) {
  const double a = static_cast<double>(r) / kLowerRows;
  return kMouthT - (kMouthT + 1.0) * a * (0.7 + 0.3 * a);
}

struct Point { double x, y, z; };

Point position(double u, double t, const FaceShape& s) {
  const double taper = 1.0 - s.jaw_taper * std::pow(std::max(0.0, -t), 2.0);
  Point p;
  p.x = 0.5 * s.width * u * taper;
  p.y = 0.5 * s.height * t;
  double z = s.depth * std::sqrt(std::max(0.02, 1.0 - 0.85 * u * u)) * (1.0 - 0.25 * t * t) - 0.7 * s.depth;
  z += s.nose * gauss(u / 0.11) * gauss((t - 0.02) / 0.2) * (0.4 + 0.6 * smoothstep(0.35, -0.15, t));
  for (double side : {-1.0, 1.0}) z -= s.eye_depth * gauss((u - side * s.eye_spacing) / 0.14) * gauss((t - 0.3) / 0.11);
  z += s.brow * gauss((t - 0.48) / 0.08) * (1.0 - u * u);
  z += s.lips * gauss(u / 0.35) * gauss((t - kMouthT) / 0.11);
  z += s.chin * gauss(u / 0.25) * gauss((t + 0.82) / 0.12);
  p.z = z;
  return p;
}

// Jaw weight on the mouth line: the lower lip moves fully in the middle, the
// corners a quarter, the cheeks beside the mouth fade out.
double seam_jaw_weight(double u) {
  const double c = 0.25, a = std::abs(u);
  if (a < kMouthHalf) return c + (1 - c) * std::sqrt(std::max(0.0, 1.0 - (a / kMouthHalf) * (a / kMouthHalf)));
  return c * gauss((a - kMouthHalf) / 0.2);
}

}  // namespace

const char* channel_name(int c) {
  static const char* names[kNumChannels] = {"jaw", "round", "spread", "close", "blink", "brow"};
  return c >= 0 && c < kNumChannels ? names[c] : "?";
}

FaceShape subject_shape(uint64_t seed, int index) {
  Rng r(seed, 1000 + static_cast<uint64_t>(index));
  FaceShape s;
  s.width = r.uniform(0.130, 0.155);
  s.height = r.uniform(0.185, 0.215);
  s.depth = r.uniform(0.040, 0.050);
  s.nose = r.uniform(0.018, 0.030);
  s.lips = r.uniform(0.005, 0.011);
  s.chin = r.uniform(0.004, 0.009);
  s.brow = r.uniform(0.003, 0.007);
  s.eye_depth = r.uniform(0.007, 0.013);
  s.jaw_taper = r.uniform(0.15, 0.35);
  s.eye_spacing = r.uniform(0.34, 0.42);
  return s;
}

Face make_face(const FaceShape& shape) {
  if (!(shape.width > 0 && shape.height > 0 && shape.depth > 0))
    throw Error("synthetic face: width, height and depth must be positive");
  Face f;
  struct VInfo { double u, t; bool lower; };
  std::vector<VInfo> info;
  auto add = [&](double u, double t, bool lower) {
    info.push_back({u, t, lower});
    return static_cast<int32_t>(info.size() - 1);
  };
  std::vector<int32_t> up((kUpperRows + 1) * kCols), lo((kLowerRows + 1) * kCols);
  for (int r = 0; r <= kUpperRows; ++r)
    for (int c = 0; c < kCols; ++c) up[r * kCols + c] = add(column_u(c), upper_t(r), false);
  for (int r = 0; r <= kLowerRows; ++r)
    for (int c = 0; c < kCols; ++c) {
      const double u = column_u(c);
      if (r == 0 && std::abs(u) >= kMouthHalf) {
        lo[c] = up[kUpperRows * kCols + c];  // closed outside the mouth
      } else {
        lo[r * kCols + c] = add(u, lower_t(r), true);
        if (r == 0) f.mouth_seam.emplace_back(up[kUpperRows * kCols + c], lo[c]);
      }
    }
  auto quads = [&](const std::vector<int32_t>& g, int rows) {
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c + 1 < kCols; ++c) {
        const int32_t a = g[r * kCols + c], b = g[r * kCols + c + 1];
        const int32_t cc = g[(r + 1) * kCols + c], d = g[(r + 1) * kCols + c + 1];
        f.mesh.faces.insert(f.mesh.faces.end(), {a, cc, d, a, d, b});  // counter-clockwise from +z
      }
  };
  quads(up, kUpperRows);
  quads(lo, kLowerRows);

  const size_t V = info.size();
  f.mesh.vertices.resize(V * 3);
  f.fields.assign(kNumChannels, std::vector<float>(V * 3, 0.0f));
  const Point mouth = position(0.0, kMouthT, shape);
  const double pivot_y = mouth.y + 0.05, pivot_z = mouth.z - 0.11;
  for (size_t i = 0; i < V; ++i) {
    const auto [u, t, lower] = info[i];
    const Point p = position(u, t, shape);
    f.mesh.vertices[3 * i] = static_cast<float>(p.x);
    f.mesh.vertices[3 * i + 1] = static_cast<float>(p.y);
    f.mesh.vertices[3 * i + 2] = static_cast<float>(p.z);
    auto set = [&](int ch, double dx, double dy, double dz) {
      f.fields[ch][3 * i] = static_cast<float>(dx);
      f.fields[ch][3 * i + 1] = static_cast<float>(dy);
      f.fields[ch][3 * i + 2] = static_cast<float>(dz);
    };
    // Jaw: rotation about a horizontal axis behind and above the mouth.
    const double ws = seam_jaw_weight(u);
    double wj = 0;
    if (lower) wj = ws + (1 - ws) * smoothstep(0.0, 0.5, (kMouthT - t) / (kMouthT + 1.0));
    else if (std::abs(u) >= kMouthHalf) wj = ws * std::pow(std::max(0.0, 1.0 - (t - kMouthT) / 0.15), 2.0);
    set(kJaw, 0.0, -wj * kJawRadians * (p.z - pivot_z), wj * kJawRadians * (p.y - pivot_y));
    // Lip channels share a weight around the mouth.
    const double g = gauss((t - kMouthT) / 0.10) * std::exp(-std::pow(u / (1.3 * kMouthHalf), 4.0));
    const double mid = std::max(0.0, 1.0 - (u / kMouthHalf) * (u / kMouthHalf));
    set(kRound, -0.35 * p.x * g, 0.0, 0.008 * g * mid);
    set(kSpread, 0.18 * p.x * g, 0.002 * g * std::min(1.0, (u / kMouthHalf) * (u / kMouthHalf)), -0.002 * g);
    set(kClose, 0.0, (lower ? 0.0006 : -0.0006) * g * mid, -0.002 * g);
    // Upper face: lids close downwards, brows rise.
    double ge = 0, gb = 0;
    for (double side : {-1.0, 1.0}) {
      ge += gauss((u - side * shape.eye_spacing) / 0.11) * gauss((t - 0.36) / 0.07);
      gb += gauss((u - side * shape.eye_spacing) / 0.2) * gauss((t - 0.5) / 0.08);
    }
    if (t < 0.3) ge *= 0.3;
    set(kBlink, 0.0, -0.007 * ge, 0.0);
    set(kBrow, 0.0, 0.005 * gb, 0.001 * gb);

    if (std::abs(u) <= 1.2 * kMouthHalf && std::abs(t - kMouthT) <= 0.1) f.lips.push_back(static_cast<int64_t>(i));
    if (!lower && t >= 0.18) f.upper_face.push_back(static_cast<int64_t>(i));
  }
  for (const auto& [a, b] : f.mouth_seam)
    if (std::abs(info[a].u) < 1e-9) f.upper_lip_mid = a, f.lower_lip_mid = b;
  return f;
}

void deform(const Face& face, const std::array<float, kNumChannels>& weights, float* out) {
  const size_t n = face.mesh.vertices.size();
  std::copy(face.mesh.vertices.begin(), face.mesh.vertices.end(), out);
  for (int c = 0; c < kNumChannels; ++c) {
    const float w = weights[c];
    if (w == 0.0f) continue;
    const float* d = face.fields[c].data();
    for (size_t i = 0; i < n; ++i) out[i] += w * d[i];
  }
}

}  // namespace codetalker::data::synth
