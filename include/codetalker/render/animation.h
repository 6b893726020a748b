// Rendering whole animations to a video (with audio) and/or PNG frames, one
// or several animations side by side with labels. What `codetalker render`,
// and `predict`/`demo --render` call.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "codetalker/render/renderer.h"

namespace codetalker::render {

// One animation: num_frames x (num_vertices*3) floats, row-major (a (T, V*3)
// or (T, V, 3) npy). Not owned.
struct Clip {
  const float* frames = nullptr;
  int64_t num_frames = 0;
  std::string label;  // drawn above the face when labels are on
};

struct RenderJob {
  std::vector<int32_t> faces;  // shared topology of every clip
  int64_t num_vertices = 0;
  std::vector<Clip> clips;     // 1 = plain video; several = side by side, left to right
  RenderSettings settings;     // one tile (rotation_center is set from the first frame)
  int fps = 30;
  std::vector<float> audio;    // mono; empty = silent video
  int audio_sample_rate = 0;
  // Reads the speech file into audio/audio_sample_rate ("" = silent video).
  void set_audio(const std::string& wav);
  std::string video_path;      // "" = no video
  std::string frames_dir;      // "" = no PNGs; else frame_000000.png ... (created if needed)
  bool labels = false;         // draw Clip::label on each tile
  std::string preset = "veryfast";  // x264 preset
  int crf = 18;
  bool quiet = false;          // no progress line
  // Per-frame rotation (Rodrigues vector, radians, about the first frame's centroid) of
  // every tile; unset = settings.rotation throughout.
  std::function<std::array<double, 3>(int64_t frame)> rotation_at;
  // Receives notes such as the audio being padded/cut (default: stderr
  // unless quiet).
  std::function<void(const std::string&)> log;
};

struct RenderSummary {
  int64_t frames = 0;
  int width = 0, height = 0;
  int64_t audio_adjustment = 0;  // samples at the input rate: >0 padded, <0 cut
  double seconds = 0;            // wall time
  double render_seconds = 0;     // of which rasterisation + readback
};

// The bundled demo's video (codetalker demo): each clip a 800x800 tile side by side
// with its label on top, in demo_look()'s three-point light, the head turning slowly
// between three-quarter views (`turn_degrees` either side of the front, one
// left-front-right-front cycle every `turn_period` seconds; 0 = front view only),
// with the speech of `wav` ("" = silent).
struct DemoVideo {
  std::vector<int32_t> faces;
  int64_t num_vertices = 0;
  std::vector<Clip> clips;
  std::string wav, video_path;
  std::string frames_dir;  // "" = no PNGs; else frame_000000.png ... as RenderJob
  int fps = 30, size = 800;
  double turn_degrees = 30.0, turn_period = 8.0;
  bool quiet = false;
};
RenderSummary render_demo_video(const DemoVideo& d);
// The yaw of the demo's turn at `seconds` (radians about y): -turn at 0, the front a
// quarter period later, +turn at half the period.
double demo_yaw(double seconds, double turn_degrees, double turn_period);

// Reads an animation .npy of shape (T, V*3) or (T, V, 3) (any float/int
// dtype, converted to float32) for a mesh of `num_vertices` vertices.
// FormatError naming the file when the shape does not fit the mesh.
struct Animation {
  std::vector<float> frames;  // T * V * 3
  int64_t num_frames = 0;
};
Animation load_animation(const std::string& path, int64_t num_vertices);

// Renders every frame. Clips of different lengths: the video has the longest
// length and shorter clips hold their last frame (logged). Audio is padded
// with silence or cut to frames/fps (logged). Throws codetalker::Error on bad
// input; no partial video or PNG is left behind (each file is written
// atomically; the video appears only when complete).
RenderSummary render_animation(const RenderJob& job);

// The common case (predict/demo --render): one animation with the released
// camera of `dataset`, the speech of `wav` ("" = silent) muxed in, 800x800.
RenderSummary render_video(const std::vector<int32_t>& faces, int64_t num_vertices, const float* frames,
                           int64_t num_frames, Dataset dataset, const std::string& wav,
                           const std::string& video_path, bool quiet);

// Labels, drawn with cairo's text rendering (a bold sans-serif face through
// fontconfig, anti-aliased) in `rgb` blended over the image. `size_px` is the
// font size in pixels; (x, y) is the top-left of the text's line box (its
// ascent above the baseline). Returns the advance width in pixels.
int draw_text(Image& image, const std::string& text, int x, int y, int size_px, const uint8_t rgb[3]);
struct TextMetrics {
  int width = 0;   // advance width
  int ascent = 0;  // baseline below the top of the line box
  int height = 0;  // ascent + descent
};
TextMetrics text_metrics(const std::string& text, int size_px);
int text_width(const std::string& text, int size_px);
// The label font size for tiles `tile_height` pixels high (800 -> 32 px, at least 10);
// labels sit size/3 below the top.
int label_font_px(int tile_height);

// Benchmark: renders `frames` frames of a synthetic talking motion on `faces`
// / `template_vertices` at `size` x `size`, first render-only, then
// render + H.264 encode (+ AAC of a tone) into a temporary file. Frames/s.
struct BenchRow {
  std::string name;
  int64_t faces = 0;
  int size = 0;
  std::string aa;  // anti-aliasing (and MSAA samples)
  double render_fps = 0, render_encode_fps = 0;  // wall clock
  // Process CPU time per frame (all threads): robust to a busy machine; on
  // N idle cores the frame rate can reach at most N * 1000 / cpu_ms.
  double render_cpu_ms = 0, render_encode_cpu_ms = 0;
  std::string gl_renderer;
};
BenchRow bench_render(const std::string& name, const std::vector<int32_t>& faces,
                      const std::vector<float>& template_vertices, Dataset dataset, int size,
                      int frames, const std::string& preset = "veryfast",
                      AntiAliasing aa = AntiAliasing::Fxaa, int msaa = 4);
std::string format_bench_table(const std::vector<BenchRow>& rows);

}  // namespace codetalker::render
