// Audio input/output: decoding (libsndfile), resampling (libsoxr) and the
// per-clip normalisation of the Wav2Vec2 feature extractor.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/error.h"

namespace codetalker::io {

// Mono audio, samples in [-1, 1] for PCM sources.
struct Audio {
  std::vector<float> samples;
  int sample_rate = 0;
};

// Limits enforced by read_audio (FormatError beyond them).
constexpr int kMinSampleRate = 1000;
constexpr int kMaxSampleRate = 768000;
constexpr double kMaxAudioSeconds = 2 * 3600.0;

// Reads any format libsndfile decodes (WAV PCM16/24/32/float, FLAC, OGG/Vorbis/Opus,
// MP3, ...) and, through FFmpeg's libraries (media.h), M4A/AAC, Opus/WebM and the
// audio track of MP4/MOV/MKV videos. Several channels are averaged to mono in
// float32, as librosa.load does.
// Throws FormatError naming `path` for missing/unreadable/empty files, WAV files
// cut short (check_wav_complete), sample rates outside [kMinSampleRate,
// kMaxSampleRate], clips longer than `max_seconds` (0 or more than
// kMaxAudioSeconds: kMaxAudioSeconds), and non-finite samples. The length limit
// is applied before decoding where the header states the length, else decoding
// stops as soon as it is passed (a long upload costs no more than the limit).
Audio read_audio(const std::string& path, double max_seconds = 0);

// A RIFF/RIFX/RF64 WAVE file (any sample format) whose header promises more audio
// data, or a longer chunk, than the file holds: FormatError naming `path` ("truncated:
// ... promises N bytes ..., the file holds M"). Both decoders would otherwise read the
// part present without a word. Files of other formats, and streamed WAVs whose data
// size says "unknown" (0xFFFFFFFF), pass.
void check_wav_complete(const std::string& path);

// A clip longer than the caller's limit (from the header, or once decoding passes it): a
// FormatError of its own so a server can answer 413 rather than 400 for a bad file.
class AudioTooLong : public FormatError {
 public:
  using FormatError::FormatError;
};

// AudioTooLong(path, "audio longer than S s; refusing more"): what both decoders throw once
// decoding passes a length limit.
[[noreturn]] void throw_audio_too_long(const std::string& path, double max_seconds);

// Channel count, rate and frame count of a file, without decoding it.
struct AudioInfo {
  int channels = 0;
  int sample_rate = 0;
  int64_t frames = 0;
};
AudioInfo audio_info(const std::string& path);

// Resamples with libsoxr SOXR_HQ on float32 (librosa's default 'soxr_hq').
// The output has exactly ceil(n * double(to) / double(from)) samples, computed
// in double as librosa does (fix_length: zero-padded or trimmed).
// from == to returns the input unchanged.
std::vector<float> resample(const std::vector<float>& samples, int from, int to);

// read_audio + resample to 16 kHz (what CodeTalker's librosa.load(sr=16000) gives).
Audio load_speech_16k(const std::string& path, double max_seconds = 0);

// (x - mean) / sqrt(var + 1e-5), population variance, exactly as numpy does it
// on float32 in transformers 4.6.1's Wav2Vec2FeatureExtractor: float32 pairwise
// summation (numpy's algorithm) for mean and variance, float32 arithmetic.
// Matches the golden audio_input.npy bit for bit. Empty input -> empty output.
std::vector<float> normalize_speech(const std::vector<float>& samples);
std::vector<float> normalize_speech(const float* samples, size_t n);

// numpy's float32 pairwise sum (np.add.reduce on a contiguous float32 array).
float numpy_pairwise_sum(const float* data, size_t n);

// Writes mono audio atomically (temporary file + rename). The container comes
// from the extension: ".flac" -> FLAC (16-bit, or 24-bit when !pcm16), anything
// else -> WAV (PCM 16-bit, or 32-bit float when !pcm16). PCM output is clipped.
void write_wav(const std::string& path, const std::vector<float>& samples, int sample_rate,
               bool pcm16 = true);

}  // namespace codetalker::io
