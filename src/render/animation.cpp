// render_animation (render thread + encode/PNG thread) and the benchmark.
#include "codetalker/render/animation.h"

#include "codetalker/io/audio.h"
#include "codetalker/progress.h"

#include <unistd.h>

#include <chrono>
#include <ctime>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <exception>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <sstream>
#include <thread>

#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/render/png.h"
#include "codetalker/render/video.h"

namespace codetalker::render {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }
double process_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

// "render: 120/300 frames  41.2 frames/s  ETA 4s" on a TTY, nothing otherwise.

// A bounded queue of frames between the render thread and the writer thread.
class FrameQueue {
 public:
  explicit FrameQueue(size_t capacity) : capacity_(capacity) {}
  bool push(Image&& img) {  // false when the consumer failed
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return q_.size() < capacity_ || failed_; });
    if (failed_) return false;
    q_.push_back(std::move(img));
    cv_.notify_all();
    return true;
  }
  bool pop(Image& out) {  // false at the end
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return !q_.empty() || closed_; });
    if (q_.empty()) return false;
    out = std::move(q_.front());
    q_.pop_front();
    cv_.notify_all();
    return true;
  }
  void close() {
    std::lock_guard<std::mutex> lock(mu_);
    closed_ = true;
    cv_.notify_all();
  }
  void fail() {
    std::lock_guard<std::mutex> lock(mu_);
    failed_ = true;
    cv_.notify_all();
  }

 private:
  size_t capacity_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Image> q_;
  bool closed_ = false, failed_ = false;
};

void blit(const Image& tile, Image& dst, int x0, int y0) {
  for (int y = 0; y < tile.height; ++y)
    std::copy(tile.rgb.begin() + size_t(y) * tile.width * 3,
              tile.rgb.begin() + size_t(y + 1) * tile.width * 3,
              dst.rgb.begin() + (size_t(y + y0) * dst.width + x0) * 3);
}

}  // namespace

Animation load_animation(const std::string& path, int64_t nv) {
  const io::Array a = io::read_npy(path);
  const bool flat = a.ndim() == 2 && a.shape[1] == nv * 3;
  const bool split = a.ndim() == 3 && a.shape[1] == nv && a.shape[2] == 3;
  if (!flat && !split) {
    std::string want = "(T, " + std::to_string(nv * 3) + ") or (T, " + std::to_string(nv) + ", 3)";
    std::string why = "animation has shape " + a.shape_str() + ", the mesh has " +
                      std::to_string(nv) + " vertices: expected " + want;
    if (a.ndim() == 2 && a.shape[1] % 3 == 0)
      why += " (this looks like an animation of a " + std::to_string(a.shape[1] / 3) +
             "-vertex mesh)";
    throw FormatError(path, why);
  }
  if (a.shape[0] <= 0) throw FormatError(path, "animation has no frames");
  if (a.dtype == io::DType::Bool) throw FormatError(path, "animation has a boolean dtype");
  Animation anim;
  anim.num_frames = a.shape[0];
  anim.frames = a.to_floats();
  for (float v : anim.frames)
    if (!std::isfinite(v)) throw FormatError(path, "animation contains NaN or infinite values");
  return anim;
}

RenderSummary render_animation(const RenderJob& job) {
  const auto t0 = Clock::now();
  auto log = job.log ? job.log : [q = job.quiet](const std::string& msg) {
    if (!q) std::cerr << "render: " << msg << "\n";
  };
  if (job.clips.empty()) throw Error("render: nothing to render (no animation)");
  if (job.video_path.empty() && job.frames_dir.empty())
    throw Error("render: neither a video path nor a frames directory was given");
  int64_t frames = 0;
  for (const Clip& c : job.clips) {
    if (!c.frames || c.num_frames <= 0)
      throw Error("render: animation '" + c.label + "' has no frames");
    frames = std::max(frames, c.num_frames);
  }
  for (const Clip& c : job.clips)
    if (c.num_frames != frames)
      log("'" + c.label + "' has " + std::to_string(c.num_frames) + " frames, the longest has " +
          std::to_string(frames) + ": holding its last frame");

  RenderSettings s = job.settings;
  // Rotation about the first frame's centroid, as the released demo does.
  {
    double c[3] = {0, 0, 0};
    const float* f0 = job.clips[0].frames;
    for (int64_t i = 0; i < job.num_vertices; ++i)
      for (int k = 0; k < 3; ++k) c[k] += f0[3 * i + k];
    for (int k = 0; k < 3; ++k) s.rotation_center[k] = c[k] / double(job.num_vertices);
  }
  Renderer renderer(job.faces, job.num_vertices, s);
  const int n = int(job.clips.size());
  const int width = s.width * n, height = s.height;

  if (!job.frames_dir.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(job.frames_dir, ec);
    if (ec || !std::filesystem::is_directory(job.frames_dir))
      throw FormatError(job.frames_dir, "cannot create the frames directory: " + ec.message());
  }
  std::unique_ptr<VideoWriter> writer;
  if (!job.video_path.empty()) {
    VideoOptions vo;
    vo.width = width;
    vo.height = height;
    vo.fps = job.fps;
    vo.preset = job.preset;
    vo.crf = job.crf;
    vo.audio = job.audio;
    vo.audio_sample_rate = job.audio_sample_rate;
    vo.num_frames = frames;
    writer = std::make_unique<VideoWriter>(job.video_path, vo);
    const int64_t adj = writer->audio_adjustment();
    if (!job.audio.empty() && adj != 0) {
      std::ostringstream msg;
      msg.precision(3);
      msg << std::fixed << "audio is " << double(job.audio.size()) / job.audio_sample_rate
          << " s, the animation " << double(frames) / job.fps << " s (" << frames << " frames at "
          << job.fps << " fps): " << (adj > 0 ? "padding it with " : "cutting ")
          << double(std::llabs(adj)) / job.audio_sample_rate << " s" << (adj > 0 ? " of silence" : "");
      log(msg.str());
    }
  }

  RenderSummary sum;
  sum.frames = frames;
  sum.width = width;
  sum.height = height;
  sum.audio_adjustment = writer ? writer->audio_adjustment() : 0;

  // Writer thread: encodes and/or writes PNGs while the next frame renders.
  FrameQueue queue(3);
  std::exception_ptr writer_error;
  int64_t written = 0;
  std::thread consumer([&] {
    try {
      Image img;
      while (queue.pop(img)) {
        if (writer) writer->write_frame(img);
        if (!job.frames_dir.empty()) {
          char name[32];
          std::snprintf(name, sizeof name, "frame_%06lld.png", static_cast<long long>(written));
          write_png((std::filesystem::path(job.frames_dir) / name).string(), img);
        }
        ++written;
      }
    } catch (...) {
      writer_error = std::current_exception();
      queue.fail();
    }
  });

  Progress progress("render", frames, "frames", job.quiet);
  std::exception_ptr render_error;
  try {
    Image tile;
    const uint8_t ink[3] = {uint8_t(s.white_background ? 0 : 255),
                            uint8_t(s.white_background ? 0 : 255),
                            uint8_t(s.white_background ? 0 : 255)};
    const int font_px = label_font_px(s.height);
    for (int64_t t = 0; t < frames; ++t) {
      const auto r0 = Clock::now();
      if (job.rotation_at) renderer.set_rotation(job.rotation_at(t));
      Image frame;
      if (n == 1) {
        renderer.render(job.clips[0].frames + std::min(t, job.clips[0].num_frames - 1) *
                                                  job.num_vertices * 3,
                        frame);
      } else {
        frame.width = width;
        frame.height = height;
        frame.rgb.resize(size_t(width) * height * 3);
        for (int i = 0; i < n; ++i) {
          const Clip& c = job.clips[size_t(i)];
          renderer.render(c.frames + std::min(t, c.num_frames - 1) * job.num_vertices * 3, tile);
          blit(tile, frame, i * s.width, 0);
        }
      }
      sum.render_seconds += since(r0);
      if (job.labels) {
        for (int i = 0; i < n; ++i) {
          const std::string& label = job.clips[size_t(i)].label;
          const int w = text_width(label, font_px);
          draw_text(frame, label, i * s.width + (s.width - w) / 2, font_px / 3, font_px, ink);
        }
      }
      if (!queue.push(std::move(frame))) break;
      progress.update(t + 1);
    }
  } catch (...) {
    render_error = std::current_exception();
  }
  queue.close();
  consumer.join();
  if (render_error) std::rethrow_exception(render_error);
  if (writer_error) std::rethrow_exception(writer_error);
  if (writer) writer->finish();
  sum.seconds = since(t0);
  return sum;
}

// ---------------------------------------------------------------- benchmark

BenchRow bench_render(const std::string& name, const std::vector<int32_t>& faces,
                      const std::vector<float>& tmpl, Dataset dataset, int size, int frames,
                      const std::string& preset, AntiAliasing aa, int msaa) {
  const int64_t nv = int64_t(tmpl.size() / 3);
  // Synthetic "talking" motion: the lower half of the face opens and closes.
  float ymin = 1e30f, ymax = -1e30f;
  for (int64_t i = 0; i < nv; ++i) ymin = std::min(ymin, tmpl[3 * i + 1]), ymax = std::max(ymax, tmpl[3 * i + 1]);
  const float ymid = 0.5f * (ymin + ymax), amp = 0.03f * (ymax - ymin);
  std::vector<float> anim(size_t(frames) * tmpl.size());
  for (int t = 0; t < frames; ++t) {
    const float open = 0.5f + 0.5f * std::sin(6.2831853f * t / 12.0f);
    float* f = anim.data() + size_t(t) * tmpl.size();
    for (int64_t i = 0; i < nv; ++i) {
      const float y = tmpl[3 * i + 1];
      const float w = y < ymid ? (ymid - y) / (ymid - ymin) : 0.0f;
      f[3 * i] = tmpl[3 * i];
      f[3 * i + 1] = y - amp * open * w;
      f[3 * i + 2] = tmpl[3 * i + 2];
    }
  }
  BenchRow row;
  row.name = name;
  row.faces = int64_t(faces.size() / 3);
  row.size = size;
  RenderSettings s = settings_for(dataset, size);
  s.aa = aa;
  s.msaa = msaa;
  row.aa = aa == AntiAliasing::Msaa ? "msaa" + std::to_string(msaa) : antialiasing_name(aa);
  {
    Renderer r(faces, nv, s);
    row.gl_renderer = r.gl_renderer();
    Image img;
    r.render(anim.data(), img);  // warm-up (shader JIT)
    const auto t0 = Clock::now();
    const double c0 = process_cpu_seconds();
    for (int t = 0; t < frames; ++t) r.render(anim.data() + size_t(t) * tmpl.size(), img);
    row.render_fps = frames / since(t0);
    row.render_cpu_ms = 1000.0 * (process_cpu_seconds() - c0) / frames;
  }
  const std::string tmp =
      (std::filesystem::temp_directory_path() / ("codetalker_bench_" + std::to_string(getpid()) + ".mp4"))
          .string();
  RenderJob job;
  job.faces = faces;
  job.num_vertices = nv;
  job.clips = {Clip{anim.data(), frames, name}};
  job.settings = s;
  job.fps = dataset_fps(dataset);
  job.audio_sample_rate = 16000;
  job.audio.resize(size_t(frames) * 16000 / size_t(job.fps));
  for (size_t i = 0; i < job.audio.size(); ++i) job.audio[i] = 0.2f * std::sin(0.1f * float(i));
  job.video_path = tmp;
  job.preset = preset;
  job.quiet = true;
  const auto t0 = Clock::now();
  const double c0 = process_cpu_seconds();
  render_animation(job);
  row.render_encode_fps = frames / since(t0);
  row.render_encode_cpu_ms = 1000.0 * (process_cpu_seconds() - c0) / frames;
  std::remove(tmp.c_str());
  return row;
}

std::string format_bench_table(const std::vector<BenchRow>& rows) {
  std::ostringstream o;
  char line[256];
  std::snprintf(line, sizeof line, "%-7s %6s %9s %-6s %11s %11s %15s %15s  %s\n", "mesh", "faces",
                "size", "aa", "render fps", "render ms", "render+enc fps", "render+enc ms",
                "GL renderer (ms = CPU time per frame, all threads)");
  o << line;
  for (const BenchRow& r : rows) {
    std::snprintf(line, sizeof line, "%-7s %6lld %4dx%-4d %-6s %11.1f %11.1f %15.1f %15.1f  %s\n",
                  r.name.c_str(), static_cast<long long>(r.faces), r.size, r.size, r.aa.c_str(), r.render_fps,
                  r.render_cpu_ms, r.render_encode_fps, r.render_encode_cpu_ms,
                  r.gl_renderer.c_str());
    o << line;
  }
  return o.str();
}

double demo_yaw(double seconds, double turn_degrees, double turn_period) {
  if (!(turn_period > 0)) return 0.0;
  return -turn_degrees * 3.14159265358979323846 / 180.0 * std::cos(2 * 3.14159265358979323846 * seconds / turn_period);
}

void RenderJob::set_audio(const std::string& wav) {
  if (wav.empty()) return;
  io::Audio a = io::read_audio(wav);
  audio = std::move(a.samples);
  audio_sample_rate = a.sample_rate;
}

RenderSummary render_demo_video(const DemoVideo& d) {
  RenderJob job;
  job.faces = d.faces;
  job.num_vertices = d.num_vertices;
  job.clips = d.clips;
  // A head of another size or place than the bundled one (a user's character): framed by its
  // box, with room for the turn.
  const RenderSettings look = demo_look(d.size);
  job.settings = d.clips.empty() || in_view(look, d.clips[0].frames, d.num_vertices)
                     ? look
                     : frame_bounding_box(look, d.clips[0].frames, d.num_vertices, 0.7);
  job.fps = d.fps;
  job.set_audio(d.wav);
  job.video_path = d.video_path;
  job.frames_dir = d.frames_dir;
  job.labels = true;
  job.quiet = d.quiet;
  const double turn = d.turn_degrees, period = d.turn_period;
  const int fps = d.fps;
  if (turn != 0)
    job.rotation_at = [turn, period, fps](int64_t t) {
      return std::array<double, 3>{0.0, demo_yaw(double(t) / fps, turn, period), 0.0};
    };
  return render_animation(job);
}

RenderSummary render_video(const std::vector<int32_t>& faces, int64_t num_vertices, const float* frames,
                           int64_t num_frames, Dataset dataset, const std::string& wav,
                           const std::string& video_path, bool quiet) {
  RenderJob job;
  job.faces = faces;
  job.num_vertices = num_vertices;
  job.clips.push_back({frames, num_frames, ""});
  job.settings = num_frames > 0 ? camera_for_mesh(settings_for(dataset), frames, num_vertices) : settings_for(dataset);
  job.fps = dataset_fps(dataset);
  job.set_audio(wav);
  job.video_path = video_path;
  job.quiet = quiet;
  return render_animation(job);
}

}  // namespace codetalker::render
