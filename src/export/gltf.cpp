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
// float32 values of the file, summed in double) and the input frames.
double max_vertex_error(const GlbInput& in, const Morphs& m) {
  const int64_t T = in.num_frames, N = int64_t(in.base.size()), K = m.count;
  auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  torch::Tensor W = torch::from_blob(const_cast<float*>(m.weights.data()), {T, K}, torch::kFloat32).to(f64);
  torch::Tensor P = torch::from_blob(const_cast<float*>(m.targets.data()), {K, N}, torch::kFloat32).to(f64);
  torch::Tensor X = torch::from_blob(const_cast<float*>(in.frames), {T, N}, torch::kFloat32).to(f64);
  torch::Tensor B = torch::from_blob(const_cast<float*>(in.base.data()), {1, N}, torch::kFloat32).to(f64);
  torch::Tensor E = W.mm(P).add_(B).sub_(X);
  return E.view({T, N / 3, 3}).square().sum(-1).max().sqrt().item<double>();
}

double max_vertex_norm(const torch::Tensor& R) {
  return R.view({R.size(0), R.size(1) / 3, 3}).square().sum(-1).max().sqrt().item<double>();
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

// PCA of the displacements D = frames - base (uncentred: weights 0 are the rest face), by the
// eigendecomposition of the T×T Gram matrix D·Dᵀ = U Λ Uᵀ in double precision. The first K
// components reconstruct D as U_K (U_Kᵀ D), the best rank-K approximation. Target k is
// m_k · u_kᵀ D and its weights u_k / m_k, with m_k the entry of u_k of largest magnitude (so
// weights lie in [-1, 1], the largest is +1, and the sign is fixed).
Morphs pca_targets(const GlbInput& in, double tolerance_abs) {
  torch::NoGradGuard no_grad;
  const int64_t T = in.num_frames, N = int64_t(in.base.size()), V = N / 3;
  auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  torch::Tensor R = torch::from_blob(const_cast<float*>(in.frames), {T, N}, torch::kFloat32).to(f64);
  R.sub_(torch::from_blob(const_cast<float*>(in.base.data()), {1, N}, torch::kFloat32).to(f64));
  torch::Tensor lambda, U;
  std::tie(lambda, U) = torch::linalg_eigh(R.mm(R.t()));
  lambda = lambda.flip(0).clamp_min(0);
  U = U.flip(1).contiguous();
  // Fix each column's sign: its entry of largest magnitude is positive.
  torch::Tensor peak = U.gather(0, U.abs().argmax(0, true));  // 1 × T
  U.div_(peak.sign().where(peak != 0, torch::ones_like(peak)));
  peak = peak.abs();

  int64_t K;
  torch::Tensor P;  // K × N: u_kᵀ D
  if (in.basis > 0) {
    K = std::min(in.basis, T);
    P = U.slice(1, 0, K).t().mm(R);
  } else {
    // The root-mean-square vertex error of K components, sqrt(Σ_{k>=K} λ_k / (T·V)), is a lower
    // bound of the max: start where it falls under the tolerance, then add one at a time.
    std::vector<double> tail(size_t(T) + 1, 0.0);
    auto lam = lambda.accessor<double, 1>();
    for (int64_t k = T - 1; k >= 0; --k) tail[size_t(k)] = tail[size_t(k + 1)] + lam[k];
    K = 1;
    while (K < T && tail[size_t(K)] / double(T * V) > tolerance_abs * tolerance_abs) ++K;
    torch::Tensor UK = U.slice(1, 0, K);
    P = UK.t().mm(R);
    R.addmm_(UK, P, 1.0, -1.0);  // the residual D - U_K U_Kᵀ D
    std::vector<torch::Tensor> rows = {P};
    while (K < T && max_vertex_norm(R) > tolerance_abs) {
      torch::Tensor u = U.slice(1, K, K + 1);  // T × 1
      torch::Tensor p = u.t().mm(R);           // u_kᵀ D = u_kᵀ R (u_k ⟂ the previous u)
      R.addmm_(u, p, 1.0, -1.0);
      rows.push_back(p);
      ++K;
    }
    P = torch::cat(rows, 0);
  }
  auto to_morphs = [&](int64_t k) {
    Morphs m;
    m.count = k;
    torch::Tensor scale = peak.slice(1, 0, k);  // 1 × k
    torch::Tensor w = U.slice(1, 0, k).div(scale).to(torch::kFloat32).contiguous();
    torch::Tensor p = P.slice(0, 0, k).mul(scale.t()).to(torch::kFloat32).contiguous();
    m.weights.assign(w.data_ptr<float>(), w.data_ptr<float>() + T * k);
    m.targets.assign(p.data_ptr<float>(), p.data_ptr<float>() + k * N);
    return m;
  };
  Morphs m = to_morphs(K);
  // Float rounding of the stored values can push a reconstruction just past the tolerance:
  // then one more component (rare; at K = T the basis is complete).
  if (in.basis < 0) {
    while (K < T && max_vertex_error(in, m) > tolerance_abs) {
      torch::Tensor u = U.slice(1, K, K + 1);
      torch::Tensor p = u.t().mm(R);
      R.addmm_(u, p, 1.0, -1.0);
      P = torch::cat({P, p}, 0);
      m = to_morphs(++K);
    }
  }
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
