#include "glb_output.h"

#include <cmath>
#include <cstdio>
#include <filesystem>

#include "codetalker/io/audio.h"

namespace codetalker::cli {

exporter::GlbInput glb_input(const Animation& res, const std::vector<float>& base, const std::vector<int32_t>& faces,
                             const std::string& frames_name, const std::string& mesh_name) {
  exporter::GlbInput in;
  in.base = base;
  in.faces = faces;
  in.frames = res.vertices.data();
  in.num_frames = res.frames;
  in.frame_floats = res.vertex_dim;
  in.fps = res.fps;
  in.frames_name = frames_name;
  in.mesh_name = mesh_name;
  return in;
}

exporter::GlbStats write_glb_file(exporter::GlbInput in, const std::string& out, const std::string& wav) {
  const std::filesystem::path parent = std::filesystem::path(out).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent);
  return exporter::write_glb(in, out, wav);
}

void check_speech(const std::string& wav, int64_t num_frames, double fps, bool quiet) {
  const io::Audio audio = io::read_audio(wav);  // refuses what is not audio, naming the file
  const double seconds = double(audio.samples.size()) / audio.sample_rate;
  if (!quiet && std::abs(seconds - double(num_frames) / fps) > 2.0 / fps)
    std::fprintf(stderr, "note: %s lasts %.2f s, the animation %.2f s (%lld frames at %g fps)\n", wav.c_str(), seconds,
                 double(num_frames) / fps, static_cast<long long>(num_frames), fps);
}

void print_glb_written(const exporter::GlbStats& s, const std::string& out, const std::string& wav) {
  std::fprintf(stderr, "%s\n", exporter::describe(s, out).c_str());
  if (!wav.empty()) std::fprintf(stderr, "  audio: %s\n", exporter::audio_path_beside(out, wav).c_str());
}

}  // namespace codetalker::cli
