// retarget::fit / Retarget: known answers on remeshed synthetic heads under a similarity
// transform, the bundled head onto real heads of other topologies, bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <iterator>
#include <map>
#include <random>

#include "codetalker/data/synth.h"
#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"
#include "test_support.h"

namespace {

using codetalker::io::Mesh;
namespace data = codetalker::data::synth;
namespace rt = codetalker::retarget;

// A remeshing of `m` that shares no vertex with it: one new vertex on every edge (at a
// random point along it), faces = each triangle's inner triangle plus, around every source
// vertex, the fan of its edges' points. vertex k lies at (1 - t) a + t b of edge (a, b).
struct Remeshed {
  Mesh mesh;
  std::vector<std::array<int, 2>> edge;
  std::vector<float> t;
};

Remeshed remesh(const Mesh& m, uint32_t seed) {
  Remeshed r;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.3f, 0.7f);
  std::map<std::pair<int, int>, int> id;
  auto point = [&](int a, int b) {
    const auto key = std::make_pair(std::min(a, b), std::max(a, b));
    auto it = id.find(key);
    if (it != id.end()) return it->second;
    const int k = static_cast<int>(r.edge.size());
    r.edge.push_back({key.first, key.second});
    r.t.push_back(u(rng));
    id[key] = k;
    return k;
  };
  std::vector<std::map<int, int>> around(static_cast<size_t>(m.num_vertices()));
  for (int64_t f = 0; f < m.num_faces(); ++f) {
    const int a = m.faces[3 * f], b = m.faces[3 * f + 1], c = m.faces[3 * f + 2];
    const int ab = point(a, b), bc = point(b, c), ca = point(c, a);
    r.mesh.faces.insert(r.mesh.faces.end(), {ab, bc, ca});
    around[static_cast<size_t>(a)][ab] = ca;  // counter-clockwise around each corner
    around[static_cast<size_t>(b)][bc] = ab;
    around[static_cast<size_t>(c)][ca] = bc;
  }
  for (const auto& ring : around) {  // closed rings only (interior vertices)
    if (ring.size() < 3) continue;
    std::vector<int> cycle = {ring.begin()->first};
    bool closed = false;
    while (cycle.size() <= ring.size()) {
      auto it = ring.find(cycle.back());
      if (it == ring.end()) break;
      if (it->second == cycle.front()) {
        closed = true;
        break;
      }
      cycle.push_back(it->second);
    }
    if (!closed || cycle.size() != ring.size()) continue;
    for (size_t k = 1; k + 1 < cycle.size(); ++k) r.mesh.faces.insert(r.mesh.faces.end(), {cycle[0], cycle[k], cycle[k + 1]});
  }
  r.mesh.vertices.resize(r.edge.size() * 3);
  for (size_t k = 0; k < r.edge.size(); ++k)
    for (int c = 0; c < 3; ++c)
      r.mesh.vertices[3 * k + c] = (1 - r.t[k]) * m.vertices[3 * static_cast<size_t>(r.edge[k][0]) + c] +
                                   r.t[k] * m.vertices[3 * static_cast<size_t>(r.edge[k][1]) + c];
  return r;
}

struct Similarity {
  double s = 100, r[9];
  double t[3] = {5, -3, 2};
  Similarity() {  // 30 degrees about y, then 10 about x
    const double a = 30 * M_PI / 180, b = 10 * M_PI / 180;
    const double ry[9] = {std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a)};
    const double rx[9] = {1, 0, 0, 0, std::cos(b), -std::sin(b), 0, std::sin(b), std::cos(b)};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        r[i * 3 + j] = 0;
        for (int k = 0; k < 3; ++k) r[i * 3 + j] += rx[i * 3 + k] * ry[k * 3 + j];
      }
  }
  void point(const float* p, float* out) const {
    for (int i = 0; i < 3; ++i) out[i] = static_cast<float>(s * (r[i * 3] * p[0] + r[i * 3 + 1] * p[1] + r[i * 3 + 2] * p[2]) + t[i]);
  }
  void vector(const float* p, float* out) const {
    for (int i = 0; i < 3; ++i) out[i] = static_cast<float>(s * (r[i * 3] * p[0] + r[i * 3 + 1] * p[1] + r[i * 3 + 2] * p[2]));
  }
};

// Jaw opening and closing, lips rounding: (T, V*3) frames of `face`.
std::vector<float> speech_like(const data::Face& face, int frames) {
  std::vector<float> out(static_cast<size_t>(frames) * face.mesh.vertices.size());
  for (int t = 0; t < frames; ++t) {
    std::array<float, data::kNumChannels> w{};
    w[data::kJaw] = 0.5f * (1 - std::cos(2 * M_PI * t / frames * 2));
    w[data::kRound] = 0.4f * static_cast<float>(std::sin(2 * M_PI * t / frames)) ;
    w[data::kSpread] = std::max(0.f, -w[data::kRound]);
    w[data::kRound] = std::max(0.f, w[data::kRound]);
    data::deform(face, w, out.data() + static_cast<size_t>(t) * face.mesh.vertices.size());
  }
  return out;
}

// The known-answer check: the transferred animation against the true one (the target
// identity's own animation, remeshed and transformed), relative to the lip region's motion.
void check_known_answer(const data::Face& source, const data::Face& target_identity, double tolerance) {
  const Remeshed rm = remesh(target_identity.mesh, 7);
  const Similarity sim;
  Mesh target = rm.mesh;
  for (size_t k = 0; k < rm.edge.size(); ++k) sim.point(&rm.mesh.vertices[3 * k], &target.vertices[3 * k]);
  const rt::Fit f = rt::fit(source.mesh, "source", target, "target", "", {});
  EXPECT_LE(f.report.face.mean, 0.3) << rt::describe(f.report);
  const rt::Retarget r(f);

  const int frames = 12;
  const std::vector<float> src = speech_like(source, frames), truth_src = speech_like(target_identity, frames);
  const std::vector<float> out = r.apply(src.data(), frames, static_cast<int64_t>(source.mesh.vertices.size()));
  std::vector<bool> lip(static_cast<size_t>(source.mesh.num_vertices()), false), still(lip.size(), true);
  for (int64_t v : source.lips) lip[static_cast<size_t>(v)] = true;
  for (size_t v = 0; v < still.size(); ++v)  // the source's scalp: vertices no channel moves
    for (const auto& field : source.fields)
      if (std::abs(field[3 * v]) + std::abs(field[3 * v + 1]) + std::abs(field[3 * v + 2]) > 0) still[v] = false;
  EXPECT_TRUE(r.inside_vertices().empty()) << "the source's own mouth cavity, remeshed: its motion is the source's";
  double lip_motion = 0, lip_error = 0, scalp_motion = 0;
  int64_t lip_n = 0, scalp_n = 0;
  const size_t vs3 = source.mesh.vertices.size(), vt3 = target.vertices.size();
  for (int t = 0; t < frames; ++t)
    for (size_t k = 0; k < rm.edge.size(); ++k) {
      const auto [a, b] = rm.edge[k];
      float d[3], truth[3];
      for (int c = 0; c < 3; ++c) {
        const size_t ia = 3 * static_cast<size_t>(a) + c, ib = 3 * static_cast<size_t>(b) + c;
        d[c] = (1 - rm.t[k]) * (truth_src[t * vs3 + ia] - target_identity.mesh.vertices[ia]) +
               rm.t[k] * (truth_src[t * vs3 + ib] - target_identity.mesh.vertices[ib]);
      }
      sim.vector(d, truth);
      double err = 0, mag = 0, moved = 0;
      for (int c = 0; c < 3; ++c) {
        const double got = out[t * vt3 + 3 * k + c] - target.vertices[3 * k + c];
        err += std::pow(got - truth[c], 2), mag += std::pow(truth[c], 2), moved += got * got;
      }
      if (lip[static_cast<size_t>(a)] && lip[static_cast<size_t>(b)]) {
        lip_motion += std::sqrt(mag), lip_error += std::sqrt(err), ++lip_n;
      }
      if (still[static_cast<size_t>(a)] && still[static_cast<size_t>(b)]) scalp_motion += std::sqrt(moved), ++scalp_n;
    }
  ASSERT_GT(lip_n, 100);
  ASSERT_GT(scalp_n, 100);
  lip_motion /= static_cast<double>(lip_n);
  EXPECT_LE(lip_error / static_cast<double>(lip_n), tolerance * lip_motion)
      << "lip error " << lip_error / lip_n << " vs lip motion " << lip_motion;
  EXPECT_LE(scalp_motion / static_cast<double>(scalp_n), 0.02 * lip_motion);
}

TEST(Retarget, KnownAnswerSameIdentityRemeshedUnderSimilarity) {
  const data::Face face = data::make_face(data::FaceShape{});
  check_known_answer(face, face, 0.03);
}

TEST(Retarget, KnownAnswerOtherIdentity) {
  const data::Face a = data::make_face(data::subject_shape(3, 0)), b = data::make_face(data::subject_shape(3, 1));
  check_known_answer(a, b, 0.10);
}

TEST(Retarget, FitFileRoundTripAndIdentityChecks) {
  const data::Face face = data::make_face(data::FaceShape{});
  const Remeshed rm = remesh(face.mesh, 3);
  const rt::Fit f = rt::fit(face.mesh, "source.ply", rm.mesh, "target.ply", "", {});
  const std::string dir = codetalker::test::temp_dir("retarget_fit");
  rt::write_fit(dir + "/a.fit", f);
  const rt::Retarget loaded(dir + "/a.fit"), direct(f);
  EXPECT_EQ(loaded.fit().target, rt::identity_of(rm.mesh));
  EXPECT_EQ(loaded.fit().source, rt::identity_of(face.mesh));
  const std::vector<float> anim = speech_like(face, 3);
  EXPECT_EQ(loaded.apply(anim.data(), 3, static_cast<int64_t>(face.mesh.vertices.size())),
            direct.apply(anim.data(), 3, static_cast<int64_t>(face.mesh.vertices.size())));
  try {
    loaded.apply(anim.data(), 1, 15069, "clip.npy");
    FAIL() << "width of another mesh accepted";
  } catch (const codetalker::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("clip.npy"), std::string::npos);
  }
  // A field of another JSON type (an edited FIT: the report's region a number) is refused
  // naming the file.
  {
    std::ifstream in(dir + "/a.fit");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string field = "\"region\":\"\"";
    const size_t at = text.find(field);
    ASSERT_NE(at, std::string::npos);
    text.replace(at, field.size(), "\"region\":5");
    std::ofstream(dir + "/edited.fit") << text;
    try {
      rt::read_fit(dir + "/edited.fit");
      FAIL() << "a FIT with a number for a string accepted";
    } catch (const codetalker::FormatError& e) {
      EXPECT_NE(std::string(e.what()).find("edited.fit: FIT file field of the wrong type"), std::string::npos) << e.what();
    }
  }
  // Landmarks: out-of-range index and unknown field are refused naming the file.
  std::ofstream(dir + "/lm.json") << R"([{"name": "a", "source": 0, "target": 99999999}])";
  EXPECT_THROW(rt::read_landmarks(dir + "/lm.json", 10, 10), codetalker::FormatError);
  std::ofstream(dir + "/lm2.json") << R"([{"name": "a", "src": 0, "source": 1, "target": 2}])";
  EXPECT_THROW(rt::read_landmarks(dir + "/lm2.json", 10, 10), codetalker::FormatError);
}

// A tube below a head's neck, `height` tall: a body (vertices then triangles appended to `m`).
void add_torso(Mesh& m, double radius, double top, double height) {
  const int around = 60, rows = 80;
  const int base = static_cast<int>(m.num_vertices());
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < around; ++j) {
      const double a = 2 * M_PI * j / around, y = top - height * i / (rows - 1);
      m.vertices.insert(m.vertices.end(), {float(radius * std::cos(a)), float(y), float(0.7 * radius * std::sin(a))});
    }
  for (int i = 0; i + 1 < rows; ++i)
    for (int j = 0; j < around; ++j) {
      const int a = base + i * around + j, b = base + i * around + (j + 1) % around, c = a + around, d = b + around;
      m.faces.insert(m.faces.end(), {a, b, c, b, d, c});
    }
}

// A character's whole body in one mesh (another subject's head on a torso five heads tall):
// as a whole it passes the head check with the face fitted onto the torso (its nose pressed
// flat: 5.9 % of the diagonal), so its ends are looked at: its head found at the top, the torso kept still, the head moving as
// it does fitted alone; the FIT is of the whole mesh. The torso alone (a tube) is refused,
// its ends included.
TEST(Retarget, HeadOnABodyIsFoundAndTheBodyKeepsStill) {
  const data::Face source = data::make_face(data::FaceShape{}), other = data::make_face(data::subject_shape(3, 1));
  double lo = 1e300, hi = -1e300, half_width = 0;
  for (size_t i = 0; i < other.mesh.vertices.size(); i += 3) {
    lo = std::min(lo, double(other.mesh.vertices[i + 1])), hi = std::max(hi, double(other.mesh.vertices[i + 1]));
    half_width = std::max(half_width, std::abs(double(other.mesh.vertices[i])));
  }
  Mesh body = other.mesh;
  add_torso(body, 1.2 * half_width, lo - 0.02 * (hi - lo), 5 * (hi - lo));
  const int64_t head_vertices = other.mesh.num_vertices();
  const rt::Fit f = rt::fit(source.mesh, "source", body, "body.obj", "", {});
  EXPECT_NE(f.report.region.find("the top 20 % of the mesh along +y"), std::string::npos) << rt::describe(f.report);
  EXPECT_EQ(f.target, rt::identity_of(body));
  const std::string dir = codetalker::test::temp_dir("retarget_body");
  rt::write_fit(dir + "/body.fit", f);
  const rt::Retarget r(dir + "/body.fit");  // read back: the whole mesh's identity and triangles
  ASSERT_EQ(r.target_vertices(), body.num_vertices() + static_cast<int64_t>(f.cut_copies.size()));
  const rt::Retarget alone(rt::fit(source.mesh, "source", other.mesh, "head.obj", "", {}));

  const int frames = 12;
  const std::vector<float> src = speech_like(source, frames);
  const std::vector<float> out = r.apply(src.data(), frames, static_cast<int64_t>(source.mesh.vertices.size()));
  const std::vector<float> ref = alone.apply(src.data(), frames, static_cast<int64_t>(source.mesh.vertices.size()));
  const size_t vb3 = static_cast<size_t>(r.target_vertices()) * 3, vh3 = static_cast<size_t>(alone.target_vertices()) * 3;
  // The torso: still below the part looked at (the top 20 % of the body), all but still in it.
  const double part_bottom = hi - 0.2 * (hi - (lo - 0.02 * (hi - lo) - 5 * (hi - lo)));
  double torso_motion = 0, below_motion = 0, lip_motion = 0, lip_difference = 0, lip_most = 0;
  for (int t = 0; t < frames; ++t) {
    for (size_t k = static_cast<size_t>(3 * head_vertices); k < body.vertices.size(); ++k) {
      const double d = std::abs(out[t * vb3 + k] - body.vertices[k]);
      torso_motion = std::max(torso_motion, d);
      if (body.vertices[k - k % 3 + 1] < part_bottom) below_motion = std::max(below_motion, d);
    }
    for (int64_t v : other.lips)
      for (size_t c = 0; c < 3; ++c) {
        const size_t k = 3 * static_cast<size_t>(v) + c;
        lip_motion += std::abs(ref[t * vh3 + k] - other.mesh.vertices[k]);
        lip_most = std::max(lip_most, double(std::abs(ref[t * vh3 + k] - other.mesh.vertices[k])));
        lip_difference += std::abs(out[t * vb3 + k] - ref[t * vh3 + k]);
      }
  }
  EXPECT_EQ(below_motion, 0);
  EXPECT_LE(torso_motion, 0.01 * lip_most);
  ASSERT_GT(lip_motion, 0);
  EXPECT_LE(lip_difference, 0.15 * lip_motion) << "the head's lips on the body against the head fitted alone";

  Mesh tube;
  add_torso(tube, 1.2 * half_width, 0, 5 * (hi - lo));
  try {
    rt::fit(source.mesh, "source", tube, "tube.obj", "", {});
    FAIL() << "a tube taken for a head";
  } catch (const codetalker::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("tube.obj: does not look like a head"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("nor does either end of it"), std::string::npos) << e.what();
  }
}

TEST(Retarget, NonHeadTargetIsRefused) {
  const data::Face face = data::make_face(data::FaceShape{});
  // A UV sphere of the head's size.
  Mesh sphere;
  const int n = 30, m = 60;
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j < m; ++j) {
      const double th = M_PI * i / n, ph = 2 * M_PI * j / m;
      sphere.vertices.insert(sphere.vertices.end(), {float(0.1 * std::sin(th) * std::cos(ph)), float(0.1 * std::cos(th)),
                                                     float(0.1 * std::sin(th) * std::sin(ph))});
    }
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < m; ++j) {
      const int a = i * m + j, b = i * m + (j + 1) % m, c = a + m, d = b + m;
      sphere.faces.insert(sphere.faces.end(), {a, c, b, b, c, d});
    }
  try {
    rt::fit(face.mesh, "source.ply", sphere, "sphere.ply", "", {});
    FAIL() << "a sphere taken for a head";
  } catch (const codetalker::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("sphere.ply: does not look like a head"), std::string::npos) << e.what();
  }
}

}  // namespace
