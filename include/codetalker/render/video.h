// In-process video encoding with FFmpeg's libraries: H.264 (libx264) yuv420p
// video and AAC audio in an MP4 (or any container libavformat picks from the
// extension), written atomically (temporary file renamed on finish()).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "codetalker/render/renderer.h"

namespace codetalker::render {

struct VideoOptions {
  int width = 800, height = 800;  // both even (yuv420p)
  int fps = 30;
  std::string preset = "veryfast";  // x264 preset; "medium" gives smaller files for more CPU
  int crf = 18;                   // x264 constant rate factor (0..51, lower = better)
  // Mono audio to mux (empty = video only). It is resampled to the AAC
  // encoder's rate when needed and padded with silence or cut to exactly the
  // video's duration (frames / fps); see VideoWriter::audio_adjustment().
  std::vector<float> audio;
  int audio_sample_rate = 0;
  int audio_bitrate = 128000;
  int64_t num_frames = 0;  // frames that will be written (needed to fit the audio)
};

class VideoWriter {
 public:
  // Opens the encoders and a temporary file next to `path`; throws
  // codetalker::Error (or FormatError naming `path`) on any failure.
  VideoWriter(const std::string& path, const VideoOptions& options);
  // An unfinished writer removes its temporary file; `path` is untouched.
  ~VideoWriter();
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;

  // Appends one frame of options.width x options.height RGB24, rows top-down.
  void write_frame(const uint8_t* rgb, int stride_bytes);
  void write_frame(const Image& image);
  // Flushes the encoders, writes the trailer, renames the file into place.
  void finish();

  int64_t frames_written() const;
  // Audio samples (at the input rate) added (>0) or cut (<0) to match the
  // video duration; 0 when they matched or there is no audio.
  int64_t audio_adjustment() const;
  int audio_output_rate() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// What a decoded video contains (libavformat/libavcodec), for tests and checks.
struct VideoProbe {
  int width = 0, height = 0;
  double fps = 0;
  int64_t video_frames = 0;       // decoded frames
  std::string video_codec, pixel_format;
  bool has_audio = false;
  std::string audio_codec;
  int audio_sample_rate = 0;
  int64_t audio_samples = 0;      // decoded samples per channel (priming trimmed)
  double audio_seconds = 0;
  double duration_seconds = 0;    // container duration
  std::vector<uint8_t> first_frame_rgb;  // RGB24 of the first frame (width*height*3)
};
VideoProbe probe_video(const std::string& path);

}  // namespace codetalker::render
