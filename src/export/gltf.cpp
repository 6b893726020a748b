// glTF 2.0 binary export (include/codetalker/export/gltf.h, docs/EXPORT.md).
#include "codetalker/export/gltf.h"

#include <chrono>
#include <cstdio>
#include <filesystem>

#include "codetalker/export/gltf_scene.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "glb_file.h"

namespace fs = std::filesystem;

namespace codetalker::exporter {

Interpolation parse_interpolation(const std::string& name) {
  if (name == "linear") return Interpolation::Linear;
  if (name == "step") return Interpolation::Step;
  throw Error("unknown interpolation '" + name + "' (linear or step)");
}

const char* interpolation_name(Interpolation i) { return i == Interpolation::Step ? "step" : "linear"; }

namespace {

// What only a single-mesh input can get wrong; the rest is checked by the scene writer.
void check_input(const GlbInput& in) {
  if (in.frames == nullptr || in.num_frames <= 0) throw FormatError(in.frames_name, "animation has no frames");
  if (in.frame_floats != 0 && in.frame_floats != int64_t(in.base.size()))
    throw FormatError(in.frames_name, "animation frames have " + std::to_string(in.frame_floats / 3) +
                                          " vertices (" + std::to_string(in.frame_floats) + " floats), the mesh " +
                                          in.mesh_name + " has " + std::to_string(in.base.size() / 3));
}

// One mesh named "face", animated by its frames.
SceneGlbInput scene_of(const GlbInput& in) {
  SceneGlbInput scene;
  SceneMeshInput face;
  face.name = "face";
  face.source = in.mesh_name;
  face.base = in.base;
  face.faces = in.faces;
  face.frames = in.frames;
  scene.meshes.push_back(std::move(face));
  scene.num_frames = in.num_frames;
  scene.fps = in.fps;
  scene.basis = in.basis;
  scene.tolerance = in.tolerance;
  scene.interpolation = in.interpolation;
  scene.audio_uri = in.audio_uri;
  scene.frames_name = in.frames_name;
  return scene;
}

GlbStats stats_of(const SceneGlbStats& s) {
  GlbStats g;
  g.frames = s.frames;
  g.vertices = s.meshes[0].vertices;
  g.triangles = s.meshes[0].triangles;
  g.targets = s.meshes[0].targets;
  g.one_per_frame = s.one_per_frame;
  g.face_size = s.face_size;
  g.max_error = s.max_error;
  g.bytes = s.bytes;
  g.seconds = s.seconds;
  return g;
}

}  // namespace

std::string glb_bytes(const GlbInput& in, GlbStats* stats) {
  const auto t0 = std::chrono::steady_clock::now();
  if (in.base.empty()) throw FormatError(in.mesh_name, "mesh has no vertices");
  check_input(in);
  SceneGlbStats s;
  std::string bytes = scene_glb_bytes(scene_of(in), &s);
  if (stats) {
    *stats = stats_of(s);
    stats->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  return bytes;
}

namespace detail {

void write_glb_with_audio(const std::string& out_path, const std::string& audio_path,
                          const std::function<std::string(const std::string& audio_uri)>& bytes) {
  if (audio_path.empty()) {
    const std::string b = bytes("");
    io::write_file_atomic(out_path, b.data(), b.size());
    return;
  }
  const std::string dst = audio_path_beside(out_path, audio_path);
  if (fs::path(dst).extension() == fs::path(out_path).extension())
    throw FormatError(audio_path, "an audio file cannot have the .glb's extension");
  const std::vector<uint8_t> audio = io::read_file(audio_path);
  const std::string b = bytes(fs::path(dst).filename().string());
  std::error_code ec;
  if (!fs::equivalent(audio_path, dst, ec)) io::write_file_atomic(dst, audio.data(), audio.size());
  io::write_file_atomic(out_path, b.data(), b.size());
}

}  // namespace detail

std::string audio_path_beside(const std::string& out_path, const std::string& audio_path) {
  return fs::path(out_path).replace_extension(fs::path(audio_path).extension()).string();
}

GlbStats write_glb(const GlbInput& in, const std::string& out_path, const std::string& audio_path) {
  GlbStats s;
  detail::write_glb_with_audio(out_path, audio_path, [&](const std::string& audio_uri) {
    if (audio_uri.empty()) return glb_bytes(in, &s);
    GlbInput with_audio = in;
    with_audio.audio_uri = audio_uri;
    return glb_bytes(with_audio, &s);
  });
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
