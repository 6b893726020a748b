// glTF 2.0 binary export (include/codetalker/export/gltf.h, docs/EXPORT.md).
#include "codetalker/export/gltf.h"

#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/render/renderer.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace codetalker::exporter {

Interpolation parse_interpolation(const std::string& name) {
  if (name == "linear") return Interpolation::Linear;
  if (name == "step") return Interpolation::Step;
  throw Error("unknown interpolation '" + name + "' (linear or step)");
}

const char* interpolation_name(Interpolation i) { return i == Interpolation::Step ? "step" : "linear"; }

namespace {

// glTF constants.
constexpr int kFloat = 5126, kUnsignedShort = 5123, kUnsignedInt = 5125;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;
constexpr uint32_t kMagic = 0x46546C67, kJsonChunk = 0x4E4F534A, kBinChunk = 0x004E4942;

void check_input(const GlbInput& in) {
  const size_t n = in.base.size();
  if (n == 0) throw FormatError(in.mesh_name, "mesh has no vertices");
  if (n % 3 != 0) throw FormatError(in.mesh_name, "vertex array of " + std::to_string(n) + " floats is not V*3");
  for (float x : in.base)
    if (!std::isfinite(x)) throw FormatError(in.mesh_name, "mesh vertices contain NaN or infinite values");
  const int64_t nv = int64_t(n / 3);
  if (in.faces.empty()) throw FormatError(in.mesh_name, "mesh has no faces (a .ply or .obj with triangles is needed)");
  if (in.faces.size() % 3 != 0)
    throw FormatError(in.mesh_name, "face array of " + std::to_string(in.faces.size()) + " indices is not F*3");
  for (size_t i = 0; i < in.faces.size(); ++i)
    if (in.faces[i] < 0 || in.faces[i] >= nv)
      throw FormatError(in.mesh_name, "face #" + std::to_string(i / 3) + " uses vertex " + std::to_string(in.faces[i]) +
                                          ", out of range for " + std::to_string(nv) + " vertices");
  if (in.frames == nullptr || in.num_frames <= 0) throw FormatError(in.frames_name, "animation has no frames");
  if (in.frame_floats != 0 && in.frame_floats != int64_t(n))
    throw FormatError(in.frames_name, "animation frames have " + std::to_string(in.frame_floats / 3) +
                                          " vertices (" + std::to_string(in.frame_floats) + " floats), the mesh " +
                                          in.mesh_name + " has " + std::to_string(nv));
  const float* end = in.frames + in.num_frames * int64_t(n);
  for (const float* p = in.frames; p != end; ++p)
    if (!std::isfinite(*p))
      throw FormatError(in.frames_name, "frame " + std::to_string((p - in.frames) / int64_t(n)) +
                                            " contains NaN or infinite values");
  if (!(in.fps > 0) || !std::isfinite(in.fps)) throw Error("fps must be positive, got " + std::to_string(in.fps));
  if (in.basis < -1) throw Error("basis must be -1 (automatic), 0 (one target per frame) or K > 0, got " +
                                 std::to_string(in.basis));
  if (in.basis == -1 && !(in.tolerance > 0)) throw Error("tolerance must be positive, got " + std::to_string(in.tolerance));
}

double bbox_diagonal(const std::vector<float>& v) {
  double lo[3], hi[3];
  for (int c = 0; c < 3; ++c) lo[c] = hi[c] = v[size_t(c)];
  for (size_t i = 0; i < v.size(); i += 3)
    for (size_t c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], double(v[i + c]));
      hi[c] = std::max(hi[c], double(v[i + c]));
    }
  return std::sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                   (hi[2] - lo[2]) * (hi[2] - lo[2]));
}

// Morph targets and their per-frame weights, as written to the file.
struct Morphs {
  int64_t count = 0;
  std::vector<float> weights;  // T * count, frame-major (the animation sampler's output)
  std::vector<float> targets;  // count * N displacements
};

// Max over frames and vertices of the distance between base + weights · targets (from the
// float32 values of the file, summed in double) and the input frames; in column blocks, so
// that no T × V*3 double array is made.
double max_vertex_error(const GlbInput& in, const Morphs& m) {
  torch::NoGradGuard no_grad;
  const int64_t T = in.num_frames, N = int64_t(in.base.size()), K = m.count;
  torch::Tensor W = torch::from_blob(const_cast<float*>(m.weights.data()), {T, K}, torch::kFloat32).to(torch::kFloat64);
  torch::Tensor P = torch::from_blob(const_cast<float*>(m.targets.data()), {K, N}, torch::kFloat32);
  torch::Tensor X = torch::from_blob(const_cast<float*>(in.frames), {T, N}, torch::kFloat32);
  torch::Tensor B = torch::from_blob(const_cast<float*>(in.base.data()), {1, N}, torch::kFloat32);
  constexpr int64_t kBlock = 3 * 2048;
  double worst = 0;
  for (int64_t c = 0; c < N; c += kBlock) {
    const int64_t e = std::min(N, c + kBlock);
    torch::Tensor E = W.mm(P.slice(1, c, e).to(torch::kFloat64))
                          .add_(B.slice(1, c, e).to(torch::kFloat64))
                          .sub_(X.slice(1, c, e).to(torch::kFloat64));
    worst = std::max(worst, E.view({T, (e - c) / 3, 3}).square().sum(-1).max().item<double>());
  }
  return std::sqrt(worst);
}

float max_vertex_norm(const torch::Tensor& R) {
  return std::sqrt(R.view({R.size(0), R.size(1) / 3, 3}).square().sum(-1).max().item<float>());
}

// One target per frame: frame t = base + target t, weights one-hot.
Morphs frame_targets(const GlbInput& in) {
  const int64_t T = in.num_frames, N = int64_t(in.base.size());
  Morphs m;
  m.count = T;
  m.targets.resize(size_t(T * N));
  for (int64_t t = 0; t < T; ++t)
    for (int64_t j = 0; j < N; ++j) m.targets[size_t(t * N + j)] = in.frames[t * N + j] - in.base[size_t(j)];
  m.weights.assign(size_t(T * T), 0.0f);
  for (int64_t t = 0; t < T; ++t) m.weights[size_t(t * T + t)] = 1.0f;
  return m;
}

// A fixed pseudo-random N × b matrix, uniform in [-1, 1) (splitmix64): the same test
// vectors on every run and thread.
torch::Tensor test_matrix(int64_t n, int64_t b, uint64_t seed) {
  std::vector<float> v(size_t(n * b));
  uint64_t x = seed;
  for (float& f : v) {
    uint64_t z = (x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    f = float(double(z >> 40) / double(1ull << 23) - 1.0);
  }
  return torch::from_blob(v.data(), {n, b}, torch::kFloat32).clone();
}

// PCA of the displacements D = frames - base (uncentred: weights 0 are the rest face).
// T × V*3 is large (a minute of VOCASET is 1800 × 15069) and the wanted rank small, so the
// principal subspace is found by a blocked randomized range finder (Halko, Martinsson &
// Tropp 2011, Alg. 4.2 with one power iteration) on the residual R = D - Q Qᵀ D: blocks of
// 8, 16, 32, 64, 64, … orthonormal columns are added to Q until the max vertex error of R is
// within the tolerance (or K columns for a fixed basis, plus 8 for accuracy). Inside span(Q)
// the exact PCA follows (eigh of the small (Qᵀ D)(Qᵀ D)ᵀ), and the basis is cut back, by
// bisection, to the fewest leading components that still meet the tolerance. Target k is m_k · u_kᵀ D and its
// weights u_k / m_k, with m_k the entry of u_k of largest magnitude (weights in [-1, 1], the
// largest +1: the sign is fixed).
Morphs pca_targets(const GlbInput& in, double tolerance_abs) {
  torch::NoGradGuard no_grad;
  const int64_t T = in.num_frames, N = int64_t(in.base.size());
  const bool fixed = in.basis > 0;
  const int64_t want = fixed ? std::min(in.basis, T) : T;         // components returned at most
  const int64_t span = fixed ? std::min(want + 8, T) : T;          // columns of Q at most
  torch::Tensor R = torch::from_blob(const_cast<float*>(in.frames), {T, N}, torch::kFloat32).clone();
  R.sub_(torch::from_blob(const_cast<float*>(in.base.data()), {1, N}, torch::kFloat32));
  std::vector<torch::Tensor> qs, ps;
  int64_t K = 0, block = 8;
  float err = max_vertex_norm(R);
  while (K < span && (fixed || K == 0 || err > tolerance_abs)) {
    const int64_t b = std::min(block, span - K);
    torch::Tensor Y = std::get<0>(torch::linalg_qr(R.mm(test_matrix(N, b, uint64_t(K) + 1))));
    Y = R.mm(R.t().mm(Y));  // one power iteration: the leading directions stand out
    for (const torch::Tensor& q : qs) Y.sub_(q.mm(q.t().mm(Y)));  // orthogonal to Q (the residual's range already
    for (const torch::Tensor& q : qs) Y.sub_(q.mm(q.t().mm(Y)));  // is, up to rounding: twice is enough)
    torch::Tensor Qb = std::get<0>(torch::linalg_qr(Y));
    torch::Tensor Pb = Qb.t().mm(R);  // Q_bᵀ D = Q_bᵀ R, as Q_b ⟂ Q
    R.addmm_(Qb, Pb, 1.0f, -1.0f);
    qs.push_back(Qb);
    ps.push_back(Pb);
    K += b;
    block = std::min<int64_t>(2 * block, 64);
    err = max_vertex_norm(R);
  }
  // The PCA inside span(Q): Qᵀ D = E Σ Vᵀ, so D ≈ (Q E)(Eᵀ Qᵀ D), columns by decreasing variance.
  torch::Tensor Q = torch::cat(qs, 1).to(torch::kFloat64), P = torch::cat(ps, 0).to(torch::kFloat64);
  torch::Tensor lambda, E;
  std::tie(lambda, E) = torch::linalg_eigh(P.mm(P.t()));
  E = E.flip(1);
  torch::Tensor U = Q.mm(E).to(torch::kFloat32).contiguous();
  P = E.t().mm(P).to(torch::kFloat32).contiguous();
  // Fix each column's sign: its entry of largest magnitude is positive.
  torch::Tensor peak = U.gather(0, U.abs().argmax(0, true));  // 1 × K
  torch::Tensor sign = peak.sign().where(peak != 0, torch::ones_like(peak));
  U.mul_(sign);
  P.mul_(sign.t());
  peak = peak.abs();

  int64_t k = std::min(K, want);
  if (!fixed && err <= tolerance_abs) {
    // R is the residual of all K components; the error of the first k is that of
    // R + Σ_{j>=k} u_j p_j. Bisect for the fewest that meet the tolerance, from below the
    // k whose root-mean-square vertex error (a lower bound of the max: the residual's energy
    // is |R|² + Σ_{j>=k} |p_j|²) is already too large.
    const double rr = R.square().sum().item<double>(), limit = tolerance_abs * tolerance_abs * double(T * (N / 3));
    torch::Tensor pp = P.square().sum(1).to(torch::kFloat64);
    auto energy = pp.accessor<double, 1>();
    int64_t lo = 0, hi = K;  // lo: too few (0 never does), hi: enough
    double tail = rr;
    for (int64_t j = K - 1; j >= 1; --j) {
      tail += energy[j];
      if (tail > limit) {
        lo = j;
        break;
      }
    }
    while (hi - lo > 1) {
      const int64_t mid = (lo + hi) / 2;
      if (max_vertex_norm(torch::addmm(R, U.slice(1, mid, K), P.slice(0, mid, K))) <= tolerance_abs) hi = mid;
      else lo = mid;
    }
    k = hi;
  }
  auto to_morphs = [&](int64_t count) {
    Morphs m;
    m.count = count;
    torch::Tensor scale = peak.slice(1, 0, count);  // 1 × count
    torch::Tensor w = U.slice(1, 0, count).div(scale).contiguous();
    torch::Tensor p = P.slice(0, 0, count).mul(scale.t()).contiguous();
    m.weights.assign(w.data_ptr<float>(), w.data_ptr<float>() + T * count);
    m.targets.assign(p.data_ptr<float>(), p.data_ptr<float>() + count * N);
    return m;
  };
  Morphs m = to_morphs(k);
  // Rounding (of the residual in float32, of the stored values) can leave the file's
  // reconstruction just past the tolerance: then one more component, while there are some.
  while (!fixed && k < K && max_vertex_error(in, m) > tolerance_abs) m = to_morphs(++k);
  return m;
}

// The binary chunk under construction: 4-byte aligned views.
struct BinWriter {
  std::string bin;
  json views = json::array(), accessors = json::array();

  int add_view(const void* data, size_t bytes, int target) {
    while (bin.size() % 4 != 0) bin.push_back('\0');
    json v = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
    if (target != 0) v["target"] = target;
    bin.append(static_cast<const char*>(data), bytes);
    views.push_back(v);
    return int(views.size()) - 1;
  }
  int add_accessor(json a) {
    accessors.push_back(std::move(a));
    return int(accessors.size()) - 1;
  }
  // A float accessor of `count` elements of `comps` components, with exact min/max when asked.
  int add_floats(const float* data, int64_t count, int comps, int target, bool bounds) {
    const int view = add_view(data, size_t(count * comps) * sizeof(float), target);
    json a = {{"bufferView", view},
              {"componentType", kFloat},
              {"count", count},
              {"type", comps == 1 ? "SCALAR" : comps == 3 ? "VEC3" : "VEC4"}};
    if (bounds) {
      std::vector<float> lo(size_t(comps), std::numeric_limits<float>::infinity()),
          hi(size_t(comps), -std::numeric_limits<float>::infinity());
      for (int64_t i = 0; i < count; ++i)
        for (int c = 0; c < comps; ++c) {
          lo[size_t(c)] = std::min(lo[size_t(c)], data[i * comps + c]);
          hi[size_t(c)] = std::max(hi[size_t(c)], data[i * comps + c]);
        }
      a["min"] = lo;
      a["max"] = hi;
    }
    return add_accessor(std::move(a));
  }
};

void put_u32(std::string& s, uint32_t v) {
  char b[4];
  std::memcpy(b, &v, 4);  // little-endian hosts (x86-64, aarch64)
  s.append(b, 4);
}

}  // namespace

std::string glb_bytes(const GlbInput& in, GlbStats* stats) {
  const auto t0 = std::chrono::steady_clock::now();
  check_input(in);
  const int64_t T = in.num_frames, N = int64_t(in.base.size()), V = N / 3, F = int64_t(in.faces.size() / 3);
  GlbStats s;
  s.frames = T;
  s.vertices = V;
  s.triangles = F;
  s.face_size = bbox_diagonal(in.base);
  s.one_per_frame = in.basis == 0;
  // A face of zero size (one point): any error is relative to 1 unit instead.
  const double tolerance_abs = in.tolerance * (s.face_size > 0 ? s.face_size : 1.0);
  Morphs m = in.basis == 0 ? frame_targets(in) : pca_targets(in, tolerance_abs);
  s.targets = m.count;
  s.max_error = max_vertex_error(in, m);

  BinWriter w;
  json attributes;
  attributes["POSITION"] = w.add_floats(in.base.data(), V, 3, kArrayBuffer, true);
  std::vector<float> normals(static_cast<size_t>(N));
  render::vertex_normals(in.base.data(), V, in.faces, normals.data());
  attributes["NORMAL"] = w.add_floats(normals.data(), V, 3, kArrayBuffer, false);
  int indices;
  if (V <= 65535) {  // 65535 itself is the primitive-restart value: never an index here
    std::vector<uint16_t> idx(in.faces.begin(), in.faces.end());
    const int view = w.add_view(idx.data(), idx.size() * 2, kElementArrayBuffer);
    indices = w.add_accessor({{"bufferView", view}, {"componentType", kUnsignedShort}, {"count", idx.size()}, {"type", "SCALAR"}});
  } else {
    std::vector<uint32_t> idx(in.faces.begin(), in.faces.end());
    const int view = w.add_view(idx.data(), idx.size() * 4, kElementArrayBuffer);
    indices = w.add_accessor({{"bufferView", view}, {"componentType", kUnsignedInt}, {"count", idx.size()}, {"type", "SCALAR"}});
  }
  std::vector<float> times(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) times[size_t(t)] = float(double(t) / in.fps);
  const int input = w.add_floats(times.data(), T, 1, 0, true);
  const int output = w.add_floats(m.weights.data(), T * m.count, 1, 0, false);
  json targets = json::array(), names = json::array();
  for (int64_t k = 0; k < m.count; ++k) {
    targets.push_back({{"POSITION", w.add_floats(m.targets.data() + k * N, V, 3, kArrayBuffer, true)}});
    char name[32];
    std::snprintf(name, sizeof name, in.basis == 0 ? "frame%05lld" : "pc%03lld", static_cast<long long>(k));
    names.push_back(name);
  }

  json extras = {{"fps", in.fps},
                 {"frames", T},
                 {"morph", in.basis == 0 ? "frames" : "pca"},
                 {"max_error", s.max_error},
                 {"face_size", s.face_size}};
  if (!in.audio_uri.empty()) extras["audio"] = in.audio_uri;
  json doc;
  doc["asset"] = {{"version", "2.0"}, {"generator", std::string("codetalker ") + CODETALKER_VERSION}};
  doc["scene"] = 0;
  doc["scenes"] = json::array({{{"name", "codetalker"}, {"nodes", {0}}, {"extras", extras}}});
  doc["nodes"] = json::array({{{"name", "face"}, {"mesh", 0}}});
  json primitive = {{"attributes", attributes}, {"indices", indices}, {"material", 0}, {"mode", 4}, {"targets", targets}};
  doc["meshes"] = json::array({{{"name", "face"},
                                {"primitives", json::array({primitive})},
                                {"weights", std::vector<double>(size_t(m.count), 0.0)},
                                {"extras", {{"targetNames", names}}}}});
  doc["materials"] = json::array({{{"name", "face"},
                                   {"pbrMetallicRoughness",
                                    {{"baseColorFactor", {0.7, 0.7, 0.7, 1.0}}, {"metallicFactor", 0.0}, {"roughnessFactor", 0.6}}},
                                   {"doubleSided", true}}});
  doc["animations"] = json::array(
      {{{"name", "speech"},
        {"channels", json::array({{{"sampler", 0}, {"target", {{"node", 0}, {"path", "weights"}}}}})},
        {"samplers", json::array({{{"input", input},
                                   {"output", output},
                                   {"interpolation", in.interpolation == Interpolation::Step ? "STEP" : "LINEAR"}}})}}});
  while (w.bin.size() % 4 != 0) w.bin.push_back('\0');
  doc["accessors"] = std::move(w.accessors);
  doc["bufferViews"] = std::move(w.views);
  doc["buffers"] = json::array({{{"byteLength", w.bin.size()}}});
  doc["extras"] = extras;

  std::string text = doc.dump();
  while (text.size() % 4 != 0) text.push_back(' ');
  const uint64_t total = 12 + 8 + text.size() + 8 + w.bin.size();
  if (total > std::numeric_limits<uint32_t>::max())
    throw FormatError(in.frames_name, "the .glb would be " + std::to_string(total >> 20) +
                                          " MiB, over glTF's 4 GiB limit: use fewer morph targets (--basis)");
  std::string out;
  out.reserve(size_t(total));
  put_u32(out, kMagic);
  put_u32(out, 2);
  put_u32(out, uint32_t(total));
  put_u32(out, uint32_t(text.size()));
  put_u32(out, kJsonChunk);
  out += text;
  put_u32(out, uint32_t(w.bin.size()));
  put_u32(out, kBinChunk);
  out += w.bin;
  s.bytes = out.size();
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (stats) *stats = s;
  return out;
}

std::string audio_path_beside(const std::string& out_path, const std::string& audio_path) {
  return fs::path(out_path).replace_extension(fs::path(audio_path).extension()).string();
}

GlbStats write_glb(const GlbInput& in, const std::string& out_path, const std::string& audio_path) {
  GlbStats s;
  if (audio_path.empty()) {
    const std::string bytes = glb_bytes(in, &s);
    io::write_file_atomic(out_path, bytes.data(), bytes.size());
    return s;
  }
  const std::string dst = audio_path_beside(out_path, audio_path);
  if (fs::path(dst).extension() == fs::path(out_path).extension())
    throw FormatError(audio_path, "an audio file cannot have the .glb's extension");
  const std::vector<uint8_t> audio = io::read_file(audio_path);
  GlbInput with_audio = in;
  with_audio.audio_uri = fs::path(dst).filename().string();
  const std::string bytes = glb_bytes(with_audio, &s);
  std::error_code ec;
  if (!fs::equivalent(audio_path, dst, ec)) io::write_file_atomic(dst, audio.data(), audio.size());
  io::write_file_atomic(out_path, bytes.data(), bytes.size());
  return s;
}

std::string describe(const GlbStats& s, const std::string& out_path) {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "wrote %s: %lld frames, %lld vertices, %lld %s, max vertex error %.3g (%.3g of the face size %.4g), "
                "%.2f MB in %.2f s",
                out_path.c_str(), static_cast<long long>(s.frames), static_cast<long long>(s.vertices),
                static_cast<long long>(s.targets),
                s.one_per_frame ? "morph targets (one per frame)" : "PCA morph targets", s.max_error,
                s.max_error_relative(), s.face_size, double(s.bytes) / 1e6, s.seconds);
  return buf;
}

}  // namespace codetalker::exporter
