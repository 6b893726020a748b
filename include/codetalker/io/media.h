// Audio in and out of media containers with FFmpeg's libraries (libavformat,
// libavcodec, libswresample): M4A/AAC, Opus/WebM, MP3, the audio track of
// MP4/MOV/MKV videos, FLV. `read_audio` (audio.h) falls back to this reader
// for what libsndfile cannot open.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace codetalker::io {

struct MediaReadOptions {
  int sample_rate = 0;   // resample to this rate with libswresample (0 = keep the stream's rate)
  std::string demuxer;   // accept only this libavformat demuxer (e.g. "flv"); "" = any of kMediaDemuxers
  double max_seconds = 0;  // refuse longer audio (0 = kMaxAudioSeconds of audio.h)
};

// The demuxers read_media_audio probes among when MediaReadOptions::demuxer is empty:
// audio files and the usual video containers, nothing that reaches other files or
// the network (no playlists, concat or image sequences). Only the `file` protocol is enabled.
extern const char* const kMediaDemuxers;

struct MediaAudio {
  std::vector<float> samples;  // mono: channels averaged in float32 (as librosa.to_mono)
  int sample_rate = 0;         // of `samples`
  int source_rate = 0;         // of the stream
  int source_channels = 0;
  std::string codec;           // decoder name, e.g. "aac"
  std::string container;       // demuxer name, e.g. "mov,mp4,m4a,3gp,3g2,mj2"
};

// Decodes the best audio stream of a media file. Throws FormatError naming `path` and the
// reason (missing file, container not allowed or not recognised, no audio stream, no decoder,
// corrupt packets, audio longer than the limit, rates out of audio.h's bounds).
MediaAudio read_media_audio(const std::string& path, const MediaReadOptions& opts = {});

// Encodes interleaved 16-bit PCM (frames*channels samples) with FFmpeg encoder `codec`
// ("aac", "libopus", "libmp3lame", "flac", "pcm_s16le", "adpcm_swf", ...) into the container
// libavformat picks from the extension (".m4a", ".mp4", ".mkv", ".webm", ".flv", ...) or
// `container` when given. Atomic: a temporary beside `path`, renamed when complete.
void write_media_audio(const std::string& path, const std::vector<int16_t>& interleaved, int channels,
                       int sample_rate, const std::string& codec, const std::string& container = "");

}  // namespace codetalker::io
