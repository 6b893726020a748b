// A procedurally generated head: a lofted surface (horizontal cross-sections
// from the neck to the crown, a pole closing the top) on a grid that is denser
// on the face, with eye sockets, eyelids over two eyeballs, a nose with
// nostril wings, lips with volume, chin, cheekbones, cheeks and ears added as
// smooth offsets; a mouth slit and two eye slits (duplicated seam vertices);
// a dark mouth cavity behind the lips; one displacement field per motion
// channel, each a smooth falloff field over the skin.
//
// Layout (metres, default shape): x to the subject's left, y up, z forward
// (the face looks along +z, towards the released VOCASET camera), the head
// centred near the origin like FLAME's template.
#include <algorithm>
#include <cmath>

#include "codetalker/data/synth.h"
#include "codetalker/io/error.h"
#include "synth_random.h"

namespace codetalker::data::synth {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kCols = 72;  // around the head, a closed loop; column kCols/2 is the face's midline
constexpr int kRows = 52;  // neck bottom to the crown; a pole vertex closes the top
constexpr double kMouthY = -0.048;  // mouth line (default layout, before subject scaling)
constexpr double kEyeY = 0.024;     // eye slit line
constexpr double kEyeX = 0.032;     // eye centre |x|
constexpr double kEyeR = 0.0122;    // eyeball radius
constexpr double kJawRadians = 0.15;  // jaw rotation for channel weight 1
constexpr double kMouthTheta = 0.37;  // mouth slit half-angle (radians of azimuth)
constexpr double kEyeHalfTheta = 0.20;  // eye slit half-angle around the eye's azimuth
constexpr double kFieldFloor = 2e-6;    // metres: a motion field fades to exactly 0 below this (per unit weight)

double gauss(double x) { return std::exp(-x * x); }
double smoothstep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3 - 2 * t);
}
double smax(double a, double b, double k) { return 0.5 * (a + b + std::sqrt((a - b) * (a - b) + k * k)); }

// The head's horizontal cross-sections, bottom to top: height y, front z (at
// the midline), z of the widest point, back z, half width, and the front
// half's superellipse exponent (2 = ellipse, < 2 pointed like a chin, > 2 flat).
struct Knot { double y, zf, zc, zb, rx, ef; };
const Knot kProfile[] = {
    {-0.190, 0.030, -0.018, -0.062, 0.053, 2.0},   // neck bottom
    {-0.150, 0.030, -0.018, -0.060, 0.051, 2.0},
    {-0.122, 0.036, -0.016, -0.062, 0.054, 2.0},   // throat
    {-0.110, 0.058, -0.012, -0.068, 0.057, 1.7},   // under the chin
    {-0.098, 0.078, -0.008, -0.074, 0.060, 1.45},  // chin bottom
    {-0.080, 0.088, -0.004, -0.082, 0.062, 1.5},   // chin
    {-0.048, 0.093, 0.000, -0.090, 0.066, 1.9},    // mouth
    {-0.020, 0.094, 0.000, -0.096, 0.071, 2.2},    // nose base
    {0.024, 0.090, -0.002, -0.101, 0.075, 2.6},    // eyes
    {0.050, 0.094, -0.005, -0.103, 0.076, 2.6},    // brows
    {0.085, 0.087, -0.010, -0.102, 0.075, 2.4},    // forehead
    {0.115, 0.070, -0.015, -0.094, 0.070, 2.2},
    {0.136, 0.042, -0.020, -0.072, 0.054, 2.1},
    {0.147, 0.006, -0.022, -0.046, 0.024, 2.0},    // crown
};
constexpr int kKnots = sizeof kProfile / sizeof kProfile[0];

// Catmull-Rom through the knots, k in [0, kKnots - 1].
Knot profile(double k) {
  k = std::clamp(k, 0.0, kKnots - 1.0);
  const int i = std::min(kKnots - 2, static_cast<int>(k));
  const double t = k - i;
  const Knot& p0 = kProfile[std::max(0, i - 1)];
  const Knot& p1 = kProfile[i];
  const Knot& p2 = kProfile[i + 1];
  const Knot& p3 = kProfile[std::min(kKnots - 1, i + 2)];
  auto cr = [t](double a, double b, double c, double d) {
    return 0.5 * (2 * b + (-a + c) * t + (2 * a - 5 * b + 4 * c - d) * t * t + (-a + 3 * b - 3 * c + d) * t * t * t);
  };
  return {cr(p0.y, p1.y, p2.y, p3.y),     cr(p0.zf, p1.zf, p2.zf, p3.zf), cr(p0.zc, p1.zc, p2.zc, p3.zc),
          cr(p0.zb, p1.zb, p2.zb, p3.zb), cr(p0.rx, p1.rx, p2.rx, p3.rx), cr(p0.ef, p1.ef, p2.ef, p3.ef)};
}

// The knot parameter at height y (y grows with k).
double k_of_y(double y) {
  double lo = 0, hi = kKnots - 1;
  for (int it = 0; it < 48; ++it) {
    const double mid = 0.5 * (lo + hi);
    (profile(mid).y < y ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

// Column azimuths: -pi (back) .. 0 (front) .. pi, three times denser at the front.
double column_theta(int c) {
  const double s = -1.0 + 2.0 * c / kCols;
  return kPi * s * (0.36 + 0.64 * s * s);
}

// Row heights (default layout): spacing by arc length of the midline profile,
// denser on the face; the rows nearest the mouth and eye lines are moved onto them.
const std::vector<double>& row_heights() {
  static const std::vector<double> rows = [] {
    const int n = 4000;
    std::vector<double> ks(n + 1), acc(n + 1, 0.0);
    for (int i = 0; i <= n; ++i) ks[i] = (kKnots - 1.0) * i / n;
    for (int i = 1; i <= n; ++i) {
      const Knot a = profile(ks[i - 1]), b = profile(ks[i]);
      const double len = std::hypot(b.y - a.y, b.zf - a.zf) + 0.3 * std::hypot(b.y - a.y, b.rx - a.rx);
      const double ym = 0.5 * (a.y + b.y);
      const double density = 1.0 + 1.6 * smoothstep(-0.125, -0.095, ym) * smoothstep(0.075, 0.045, ym);
      acc[i] = acc[i - 1] + len * density;
    }
    std::vector<double> y(kRows);
    size_t j = 0;
    for (int r = 0; r < kRows; ++r) {
      const double target = acc[n] * r / (kRows - 0.6);  // the last row stops short of the crown
      while (j + 1 < ks.size() && acc[j + 1] < target) ++j;
      y[r] = profile(ks[j]).y;
    }
    for (double line : {kMouthY, kEyeY}) {
      int best = 0;
      for (int r = 1; r < kRows; ++r)
        if (std::abs(y[r] - line) < std::abs(y[best] - line)) best = r;
      y[best] = line;
    }
    return y;
  }();
  return rows;
}
int row_at(double y) {
  const auto& rows = row_heights();
  return static_cast<int>(std::find(rows.begin(), rows.end(), y) - rows.begin());
}

struct Point { double x, y, z; };

// The front z of the eyeball (default layout) at (x, y) inside its disc, or -inf outside.
struct EyeballFrame { double cx, cy, cz; };

// Base cross-section point (no features).
Point base_point(double theta, double y) {
  const Knot p = profile(k_of_y(y));
  const double s = std::sin(theta), c = std::cos(theta);
  const double e = c > 0 ? p.ef : 2.2;
  Point q;
  q.x = p.rx * (s < 0 ? -1 : 1) * std::pow(std::abs(s), 2.0 / e);
  q.y = p.y;
  q.z = c > 0 ? p.zc + (p.zf - p.zc) * std::pow(c, 2.0 / e) : p.zc - (p.zc - p.zb) * std::pow(-c, 2.0 / e);
  return q;
}

// Smooth facial relief added to the front (z offsets in metres), default layout.
double relief(double x, double y, const FaceShape& s) {
  const double ax = std::abs(x);
  double dz = 0;
  // Nose: a ridge from the bridge to the tip, then the underside back to the lip.
  const double yt = -0.012;  // tip height
  double prof;
  if (y >= yt) prof = 0.72 * smoothstep(0.046, yt, y) + 0.28 * smoothstep(0.058, 0.036, y);
  else prof = smoothstep(-0.029, yt - 0.002, y);
  const double w = s.nose_width * (0.0062 + 0.0052 * smoothstep(0.03, yt, y));
  dz += s.nose * prof * gauss(x / w);
  // Nostril wings.
  dz += 0.42 * s.nose * gauss((ax - 0.0135 * s.nose_width) / 0.0062) * gauss((y + 0.019) / 0.0065);
  // Eye sockets, brow ridge, cheekbones, cheeks.
  dz -= s.eye_depth * gauss((ax - kEyeX) / 0.019) * gauss((y - kEyeY - 0.001) / 0.014);
  dz += s.brow * gauss((y - 0.046) / 0.008) * gauss((ax - 0.026) / 0.03);
  dz += s.cheeks * gauss((ax - 0.046) / 0.016) * gauss((y - 0.0) / 0.014);
  dz += 0.8 * s.cheeks * gauss((ax - 0.036) / 0.016) * gauss((y + 0.03) / 0.016);
  // Philtrum and lips: volume above and below the mouth line, rolling into it.
  const double lx = std::exp(-std::pow(x / 0.026, 4.0));
  dz += 0.35 * s.lips * gauss(x / 0.008) * gauss((y - kMouthY - 0.013) / 0.007);
  dz += s.lips * lx * (0.9 * gauss((y - kMouthY - 0.0052) / 0.0042) + 1.15 * gauss((y - kMouthY + 0.0066) / 0.0052));
  dz -= 0.6 * s.lips * std::exp(-std::pow(x / 0.022, 4.0)) * gauss((y - kMouthY + 0.0175) / 0.0045);  // below the lip
  // Chin.
  dz += s.chin * gauss(x / 0.017) * gauss((y + 0.083) / 0.012);
  return dz;
}

// Ears: a bump sticking out sideways at the sides of the head.
double ear(double theta, double y) {
  const double side = std::abs(theta);
  return 0.010 * gauss((side - 1.75) / 0.14) * gauss((y - 0.008) / 0.018);
}

// Lid offsets at rest: the eye slit's upper edge raised, the lower lowered.
double opening(double theta, double side_theta, double height) {
  const double u = (theta - side_theta) / kEyeHalfTheta;
  return std::abs(u) < 1 ? height * (1 - u * u) : 0.0;
}

// Skin position (default layout) at grid point (theta, y) before the lids are laid on the eyeballs.
Point raw_skin(double theta, double y, const FaceShape& s) {
  Point q = base_point(theta, y);
  const double front = std::max(0.0, std::cos(theta));
  q.z += relief(q.x, q.y, s) * std::pow(front, 1.5);
  q.x += (theta < 0 ? -1 : 1) * ear(theta, y);
  return q;
}

double eye_theta(int side) { return side * std::asin(kEyeX / profile(k_of_y(kEyeY)).rx); }

// The eyeball centre (default layout): its front just ahead of the socket's floor.
Point eyeball_centre(int side, const FaceShape& s) {
  const Point q = raw_skin(eye_theta(side), kEyeY, s);
  return {side * kEyeX, kEyeY, q.z + 0.0016 - kEyeR};
}

// Skin position with the lids lying on the eyeballs.
Point skin_point(double theta, double y, const FaceShape& s) {
  Point q = raw_skin(theta, y, s);
  if (std::cos(theta) < 0.5) return q;
  for (int side : {-1, 1}) {
    const Point c = eyeball_centre(side, s);
    const double dx = q.x - c.x, dy = q.y - c.y, rho = std::sqrt(dx * dx + dy * dy);
    const double reach = 1.7 * kEyeR;
    if (rho >= reach) continue;
    const double zs = c.z + std::sqrt(std::max(0.0, kEyeR * kEyeR - std::min(rho * rho, kEyeR * kEyeR)));
    const double fade = smoothstep(reach, kEyeR, rho);
    q.z = smax(q.z, zs + 0.0014 - (1 - fade) * 0.012, 0.002);
  }
  return q;
}

// Per-vertex layout information.
struct VInfo {
  enum Kind { Skin, Eyeball, Cavity } kind = Skin;
  double theta = 0, y = 0;  // skin: grid coordinates (default layout)
  int seam = 0;             // seam copies: +1 upper edge (and everything not on a lower copy), -1 lower edge
  bool mouth = false;       // on the mouth seam
  int eye = 0;              // on an eye seam: -1 right / +1 left eye
  Point p{0, 0, 0};         // eyeball / cavity vertices: position (default layout)
};

}  // namespace

const char* channel_name(int c) {
  static const char* names[kNumChannels] = {"jaw", "round", "spread", "close", "blink", "brow", "upper_lip", "lower_lip"};
  return c >= 0 && c < kNumChannels ? names[c] : "?";
}

FaceShape subject_shape(uint64_t seed, int index) {
  Rng r(seed, 1000 + static_cast<uint64_t>(index));
  FaceShape s;
  s.width = r.uniform(0.142, 0.160);
  s.height = r.uniform(0.225, 0.250);
  s.depth = r.uniform(0.190, 0.210);
  s.nose = r.uniform(0.017, 0.026);
  s.nose_width = r.uniform(0.85, 1.2);
  s.lips = r.uniform(0.0055, 0.0085);
  s.chin = r.uniform(0.003, 0.008);
  s.brow = r.uniform(0.002, 0.006);
  s.eye_depth = r.uniform(0.006, 0.011);
  s.cheeks = r.uniform(0.002, 0.006);
  s.jaw_taper = r.uniform(-0.05, 0.12);
  return s;
}

Face make_face(const FaceShape& shape) {
  if (!(shape.width > 0 && shape.height > 0 && shape.depth > 0))
    throw Error("synthetic face: width, height and depth must be positive");
  const FaceShape def;
  const double sx = shape.width / def.width, sy = shape.height / def.height, sz = shape.depth / def.depth;
  const auto& rows = row_heights();
  const int mouth_row = row_at(kMouthY), eye_row = row_at(kEyeY);
  Face f;
  std::vector<VInfo> info;
  auto add = [&](const VInfo& v) {
    info.push_back(v);
    return static_cast<int32_t>(info.size() - 1);
  };
  // The skin grid; g[r][c] is the vertex above row r's seams, lo[r][c] the one below (the same
  // vertex except on a seam).
  std::vector<int32_t> g(kRows * kCols), lo(kRows * kCols);
  const double eye_t[2] = {eye_theta(-1), eye_theta(1)};
  for (int r = 0; r < kRows; ++r)
    for (int c = 0; c < kCols; ++c) {
      const double th = column_theta(c);
      VInfo v;
      v.theta = th;
      v.y = rows[r];
      const bool in_mouth = r == mouth_row && std::abs(th) < kMouthTheta;
      int eye = 0;
      if (r == eye_row)
        for (int side : {-1, 1})
          if (std::abs(th - eye_t[side > 0]) < kEyeHalfTheta) eye = side;
      v.mouth = in_mouth;
      v.eye = eye;
      v.seam = in_mouth || eye ? 1 : 0;
      g[r * kCols + c] = add(v);
      if (in_mouth || eye) {
        v.seam = -1;
        lo[r * kCols + c] = add(v);
        if (in_mouth) f.mouth_seam.emplace_back(g[r * kCols + c], lo[r * kCols + c]);
      } else {
        lo[r * kCols + c] = g[r * kCols + c];
      }
    }
  for (int r = 0; r + 1 < kRows; ++r)
    for (int c = 0; c < kCols; ++c) {
      const int c1 = (c + 1) % kCols;
      const int32_t a = g[r * kCols + c], b = g[r * kCols + c1];  // row r (above its seam)
      const int32_t cc = lo[(r + 1) * kCols + c], d = lo[(r + 1) * kCols + c1];  // row r+1 (below its seam)
      // Outward normals: columns run from the back (-pi) through the subject's right side (-x)
      // to the front, so (a, b, d) is counter-clockwise seen from outside.
      f.mesh.faces.insert(f.mesh.faces.end(), {a, b, d, a, d, cc});
    }
  {  // The crown.
    VInfo v;
    v.theta = 0;
    v.y = profile(kKnots - 1).y;
    const int32_t pole = add(v);
    info.back().kind = VInfo::Skin;
    for (int c = 0; c < kCols; ++c) {
      const int r = kRows - 1;
      f.mesh.faces.insert(f.mesh.faces.end(), {g[r * kCols + c], g[r * kCols + (c + 1) % kCols], pole});
    }
  }
  // Eyeballs: UV spheres, pole forward.
  for (int side : {-1, 1}) {
    const Point ctr = eyeball_centre(side, shape);
    constexpr int kRing = 14, kLat = 7;
    VInfo v;
    v.kind = VInfo::Eyeball;
    v.p = {ctr.x, ctr.y, ctr.z + kEyeR};
    const int32_t front = add(v);
    std::vector<int32_t> ring_idx;
    for (int l = 1; l <= kLat; ++l) {
      const double a = kPi * l / (kLat + 1);
      for (int k = 0; k < kRing; ++k) {
        const double b = 2 * kPi * k / kRing;
        v.p = {ctr.x + kEyeR * std::sin(a) * std::cos(b), ctr.y + kEyeR * std::sin(a) * std::sin(b),
               ctr.z + kEyeR * std::cos(a)};
        ring_idx.push_back(add(v));
      }
    }
    v.p = {ctr.x, ctr.y, ctr.z - kEyeR};
    const int32_t back = add(v);
    for (int k = 0; k < kRing; ++k)
      f.mesh.faces.insert(f.mesh.faces.end(), {front, ring_idx[k], ring_idx[(k + 1) % kRing]});
    for (int l = 0; l + 1 < kLat; ++l)
      for (int k = 0; k < kRing; ++k) {
        const int32_t a = ring_idx[l * kRing + k], b = ring_idx[l * kRing + (k + 1) % kRing];
        const int32_t c = ring_idx[(l + 1) * kRing + k], d = ring_idx[(l + 1) * kRing + (k + 1) % kRing];
        f.mesh.faces.insert(f.mesh.faces.end(), {a, c, d, a, d, b});
      }
    for (int k = 0; k < kRing; ++k)
      f.mesh.faces.insert(f.mesh.faces.end(),
                          {back, ring_idx[(kLat - 1) * kRing + (k + 1) % kRing], ring_idx[(kLat - 1) * kRing + k]});
  }
  {  // Mouth cavity: a curved sheet behind the lips whose normals face backwards (unlit: dark).
    const Point m = raw_skin(0.0, kMouthY, shape);
    constexpr int kCx = 9, kCy = 6;
    std::vector<int32_t> idx;
    for (int j = 0; j < kCy; ++j)
      for (int i = 0; i < kCx; ++i) {
        const double u = -1.0 + 2.0 * i / (kCx - 1), t = static_cast<double>(j) / (kCy - 1);
        VInfo v;
        v.kind = VInfo::Cavity;
        v.p = {0.022 * u, kMouthY - 0.026 + 0.036 * t, m.z - 0.013 - 0.012 * u * u};
        idx.push_back(add(v));
      }
    for (int j = 0; j + 1 < kCy; ++j)
      for (int i = 0; i + 1 < kCx; ++i) {
        const int32_t a = idx[j * kCx + i], b = idx[j * kCx + i + 1], c = idx[(j + 1) * kCx + i],
                      d = idx[(j + 1) * kCx + i + 1];
        f.mesh.faces.insert(f.mesh.faces.end(), {a, d, b, a, c, d});  // clockwise from the front: faces -z
      }
  }

  // Positions and fields (default layout), then the subject's scaling.
  const size_t V = info.size();
  f.mesh.vertices.resize(V * 3);
  f.fields.assign(kNumChannels, std::vector<float>(V * 3, 0.0f));
  const double pivot_y = -0.004, pivot_z = -0.030;  // jaw hinge, in front of the ears
  const double mouth_corner = std::sin(kMouthTheta) * profile(k_of_y(kMouthY)).rx;
  for (size_t i = 0; i < V; ++i) {
    const VInfo& v = info[i];
    Point p = v.p;
    double field[kNumChannels][3] = {};
    if (v.kind == VInfo::Skin) {
      // The eye slits are open at rest: the upper edge raised, the lower lowered, along the surface.
      double y = v.y, y_closed = v.y;
      const double ea = std::abs(v.y - kEyeY);
      for (int side : {-1, 1}) {
        const double up = opening(v.theta, eye_t[side > 0], 0.0078), down = opening(v.theta, eye_t[side > 0], 0.0042);
        const bool below = v.y < kEyeY || (v.eye == side && v.seam < 0);
        if (below) {
          const double fall = std::pow(std::max(0.0, 1.0 - ea / 0.011), 2.0);
          y -= down * fall;
          y_closed -= down * fall - 0.0012 * fall * (down > 0);
        } else {
          const double fall = std::pow(std::max(0.0, 1.0 - ea / 0.016), 2.0);
          y += up * fall;
          y_closed += (up - (up + down - 0.0012 * (down > 0))) * fall;
        }
      }
      p = skin_point(v.theta, y, shape);
      if (y_closed != y) {
        const Point pc = skin_point(v.theta, y_closed, shape);
        field[kBlink][0] = pc.x - p.x, field[kBlink][1] = pc.y - p.y, field[kBlink][2] = pc.z - p.z;
      }
      const double front = std::max(0.0, std::cos(v.theta));
      const double X = p.x, Y = p.y;
      const bool lower = Y < kMouthY || (v.mouth && v.seam < 0);
      // Jaw: a rotation about the hinge, its weight a smooth field over the lower face; on
      // the mouth seam the lower lip counts as further below the line, the upper as above.
      const double um = std::min(1.0, std::abs(X) / mouth_corner);
      const double in_mouth = std::abs(v.theta) < kMouthTheta ? std::pow(1 - um * um, 0.75) : 0.0;
      double d = kMouthY - Y;
      if (lower) d += 0.02 * in_mouth * (std::abs(v.theta) < kMouthTheta);
      else d -= 0.008 * in_mouth * (std::abs(v.theta) < kMouthTheta);
      double wj = smoothstep(-0.008, 0.02, d) * smoothstep(-0.05, 0.0, p.z) * (1 - 0.75 * smoothstep(-0.105, -0.15, Y));
      field[kJaw][1] = -wj * kJawRadians * (p.z - pivot_z);
      field[kJaw][2] = wj * kJawRadians * (Y - pivot_y);
      // Lips: rounding, spreading, closure; upper and lower lip on their own.
      const double gx = std::exp(-std::pow(X / (1.45 * mouth_corner), 4.0)) * front;
      const double gm = gx * gauss((Y - kMouthY) / 0.014);
      const double mid = std::max(0.0, 1.0 - um * um);
      field[kRound][0] = -0.32 * X * gm;
      field[kRound][2] = 0.0065 * gm * (0.4 + 0.6 * mid);
      field[kRound][1] = (lower ? 0.0012 : -0.0008) * gm * mid;
      const double cheek = gauss((std::abs(X) - 0.034) / 0.014) * gauss((Y + 0.028) / 0.016) * front;
      field[kSpread][0] = 0.17 * X * gm + (X < 0 ? -1 : 1) * 0.0012 * cheek;
      field[kSpread][1] = 0.0022 * gm * std::min(1.0, um * um) + 0.0016 * cheek;
      field[kSpread][2] = -0.0018 * gm * mid + 0.0008 * cheek;
      const double lipband = gx * gauss((Y - kMouthY) / 0.009) * mid;
      field[kClose][1] = (lower ? 0.0010 : -0.0010) * lipband;
      field[kClose][2] = -0.0015 * lipband;
      const double upper_lip = gx * gauss((Y - kMouthY - 0.005) / 0.009) * (lower ? 0.0 : 1.0);
      field[kUpperLip][1] = 0.0032 * upper_lip * (0.5 + 0.5 * mid);
      field[kUpperLip][2] = 0.0012 * upper_lip;
      const double lower_lip = gx * gauss((Y - kMouthY + 0.006) / 0.009) * (lower ? 1.0 : 0.0);
      field[kLowerLip][1] = 0.0030 * lower_lip * (0.5 + 0.5 * mid);
      field[kLowerLip][2] = -0.0032 * lower_lip * (0.4 + 0.6 * mid);
      // Brows rise.
      double gb = 0;
      for (int side : {-1, 1}) gb += gauss((X - side * 0.03) / 0.022) * gauss((Y - 0.047) / 0.012);
      field[kBrow][1] = 0.0045 * gb * front;
      field[kBrow][2] = 0.0008 * gb * front;

      // Compact support: a channel's displacement fades smoothly to exactly 0 where it is weaker
      // than a few micrometres (per unit weight), so the skull, neck and ears never move at all
      // instead of by gaussian tails of 1e-20 m (exact zeros let stage I keep them exactly still).
      for (auto& fc : field) {
        const double norm = std::sqrt(fc[0] * fc[0] + fc[1] * fc[1] + fc[2] * fc[2]);
        const double keep = smoothstep(kFieldFloor, 4 * kFieldFloor, norm);
        for (double& x : fc) x *= keep;
      }

      if (front > 0.3 && std::abs(X) <= 1.25 * mouth_corner && std::abs(Y - kMouthY) <= 0.011)
        f.lips.push_back(static_cast<int64_t>(i));
      if (front > 0.3 && Y >= kEyeY - 0.012 && Y <= 0.1) f.upper_face.push_back(static_cast<int64_t>(i));
    }
    // The subject's proportions: overall size and a narrower or wider jaw.
    const double taper = 1.0 - shape.jaw_taper * smoothstep(-0.02, -0.1, p.y) * smoothstep(-0.16, -0.11, p.y);
    const double ax = sx * taper;
    f.mesh.vertices[3 * i] = static_cast<float>(ax * p.x);
    f.mesh.vertices[3 * i + 1] = static_cast<float>(sy * p.y);
    f.mesh.vertices[3 * i + 2] = static_cast<float>(sz * p.z);
    for (int ch = 0; ch < kNumChannels; ++ch) {
      f.fields[ch][3 * i] = static_cast<float>(ax * field[ch][0]);
      f.fields[ch][3 * i + 1] = static_cast<float>(sy * field[ch][1]);
      f.fields[ch][3 * i + 2] = static_cast<float>(sz * field[ch][2]);
    }
  }
  for (const auto& [a, b] : f.mouth_seam)
    if (std::abs(info[a].theta) < 1e-9) f.upper_lip_mid = a, f.lower_lip_mid = b;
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
