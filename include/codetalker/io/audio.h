// Audio input/output: decoding (libsndfile), resampling (libsoxr) and the
// per-clip normalisation of the Wav2Vec2 feature extractor.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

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
// Throws FormatError naming `path` for missing/unreadable/empty files, sample
// rates outside [kMinSampleRate, kMaxSampleRate], clips longer than
// kMaxAudioSeconds, and non-finite samples.
Audio read_audio(const std::string& path);
// read_audio that stops decoding after `max_seconds` (plus one sample): a longer clip comes
// back with more than max_seconds * sample_rate samples and its rest never decoded, so a
// server can refuse it without the time and memory of the whole file. (FFmpeg formats:
// FormatError "audio longer than N s".)
Audio read_audio(const std::string& path, double max_seconds);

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
Audio load_speech_16k(const std::string& path);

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
