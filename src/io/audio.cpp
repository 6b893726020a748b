#include "codetalker/io/audio.h"

#include <sndfile.h>
#include <soxr.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <memory>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/media.h"
#include "codetalker/io/reading.h"

namespace codetalker::io {
namespace {

struct SndCloser {
  void operator()(SNDFILE* f) const { sf_close(f); }
};
using SndPtr = std::unique_ptr<SNDFILE, SndCloser>;

SndPtr open_for_read(const std::string& path, SF_INFO* info) {
  if (::access(path.c_str(), F_OK) != 0) throw FormatError(path, "audio file does not exist");
  *info = SF_INFO{};
  SNDFILE* f = sf_open(path.c_str(), SFM_READ, info);
  if (!f) {
    throw FormatError(path, std::string("cannot decode audio (") + sf_strerror(nullptr) + ")");
  }
  return SndPtr(f);
}

void check_info(const std::string& path, const SF_INFO& info, bool check_length = true) {
  if (info.channels <= 0) throw FormatError(path, "audio has no channels");
  if (info.samplerate < kMinSampleRate || info.samplerate > kMaxSampleRate) {
    throw FormatError(path, "unsupported sample rate " + std::to_string(info.samplerate) +
                                " Hz (allowed " + std::to_string(kMinSampleRate) + ".." +
                                std::to_string(kMaxSampleRate) + ")");
  }
  if (info.frames <= 0) throw FormatError(path, "audio file has no samples");
  const double seconds = double(info.frames) / info.samplerate;
  if (check_length && seconds > kMaxAudioSeconds) {
    throw FormatError(path, "audio is " + std::to_string(seconds) + " s long; refusing more than " +
                                std::to_string(kMaxAudioSeconds) + " s");
  }
}

std::string lower_extension(const std::string& path) {
  const auto dot = path.find_last_of('.');
  const auto slash = path.find_last_of('/');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string ext = path.substr(dot + 1);
  for (auto& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

}  // namespace

AudioInfo audio_info(const std::string& path) {
  SF_INFO info;
  SndPtr f = open_for_read(path, &info);
  return AudioInfo{info.channels, info.samplerate, int64_t(info.frames)};
}

static Audio decode_audio_file(const std::string& path, double max_seconds);

Audio read_audio(const std::string& path) {
  return guard_reading(path, [&] { return decode_audio_file(path, 0); });
}

Audio read_audio(const std::string& path, double max_seconds) {
  return guard_reading(path, [&] { return decode_audio_file(path, std::min(max_seconds, kMaxAudioSeconds)); });
}

// max_seconds > 0: decode at most that much (plus one sample) whatever the header says.
static Audio decode_audio_file(const std::string& path, double max_seconds) {
  if (::access(path.c_str(), F_OK) != 0) throw FormatError(path, "audio file does not exist");
  SF_INFO info{};
  SndPtr f(sf_open(path.c_str(), SFM_READ, &info));
  if (!f) {
    // Not a libsndfile format (M4A/AAC, Opus in WebM, a video's audio track, ...): FFmpeg's libraries.
    std::string sndfile_error = sf_strerror(nullptr);
    if (!sndfile_error.empty() && sndfile_error.back() == '.') sndfile_error.pop_back();
    try {
      MediaReadOptions opts;
      opts.max_seconds = max_seconds;
      MediaAudio m = read_media_audio(path, opts);
      return Audio{std::move(m.samples), m.sample_rate};
    } catch (const FormatError& e) {
      std::string why = e.what();  // "<path>: <reason>"
      if (why.rfind(path + ": ", 0) == 0) why = why.substr(path.size() + 2);
      throw FormatError(path, "cannot decode audio (libsndfile: " + sndfile_error + "; FFmpeg: " + why + ")");
    }
  }
  check_info(path, info, max_seconds <= 0);
  const size_t limit = max_seconds > 0 ? std::min(size_t(info.frames), size_t(max_seconds * info.samplerate) + 1)
                                       : size_t(info.frames);
  const int ch = info.channels;
  Audio out;
  out.sample_rate = info.samplerate;
  out.samples.reserve(limit);
  constexpr sf_count_t kChunk = 8192;
  std::vector<float> buf(size_t(kChunk) * size_t(ch));
  for (;;) {
    const sf_count_t got = sf_readf_float(f.get(), buf.data(), kChunk);
    if (got <= 0) break;
    for (sf_count_t i = 0; i < got; ++i) {
      const float* frame = &buf[size_t(i) * size_t(ch)];
      float v;
      if (ch == 1) {
        v = frame[0];
      } else {
        // librosa.to_mono: np.mean over channels in float32 (sequential sum, then / ch).
        float s = 0.0f;
        for (int c = 0; c < ch; ++c) s += frame[c];
        v = s / float(ch);
      }
      if (!std::isfinite(v)) {
        throw FormatError(path, "non-finite sample at frame " + std::to_string(out.samples.size()));
      }
      out.samples.push_back(v);
    }
    if (max_seconds > 0 && out.samples.size() >= limit) {  // the caller's limit: the rest is never decoded
      out.samples.resize(limit);
      break;
    }
    if (out.samples.size() > size_t(info.frames)) break;  // never trust the header beyond
  }
  if (sf_error(f.get()) != SF_ERR_NO_ERROR) {
    throw FormatError(path, std::string("audio decode error: ") + sf_strerror(f.get()));
  }
  if (out.samples.empty()) throw FormatError(path, "audio file has no decodable samples");
  return out;
}

std::vector<float> resample(const std::vector<float>& samples, int from, int to) {
  if (from <= 0 || to <= 0) {
    throw Error("resample: sample rates must be positive (got " + std::to_string(from) + " -> " +
                std::to_string(to) + ")");
  }
  if (from == to || samples.empty()) return samples;
  const double ratio = double(to) / double(from);
  const size_t olen = size_t(std::ceil(double(samples.size()) * ratio));
  std::vector<float> out(olen, 0.0f);
  const soxr_io_spec_t io = soxr_io_spec(SOXR_FLOAT32_I, SOXR_FLOAT32_I);
  const soxr_quality_spec_t q = soxr_quality_spec(SOXR_HQ, 0);
  size_t odone = 0;
  const soxr_error_t err = soxr_oneshot(double(from), double(to), 1, samples.data(), samples.size(),
                                        nullptr, out.data(), olen, &odone, &io, &q, nullptr);
  if (err) throw Error(std::string("resample: libsoxr failed: ") + err);
  // odone <= olen; the rest stays zero (librosa's fix_length pads with zeros).
  return out;
}

Audio load_speech_16k(const std::string& path) {
  Audio a = read_audio(path);
  a.samples = resample(a.samples, a.sample_rate, 16000);
  a.sample_rate = 16000;
  return a;
}

float numpy_pairwise_sum(const float* a, size_t n) {
  if (n < 8) {
    float res = -0.0f;
    for (size_t i = 0; i < n; ++i) res += a[i];
    return res;
  }
  if (n <= 128) {
    float r[8];
    for (int j = 0; j < 8; ++j) r[j] = a[j];
    size_t i = 8;
    for (; i < n - (n % 8); i += 8) {
      for (int j = 0; j < 8; ++j) r[j] += a[i + size_t(j)];
    }
    float res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += a[i];
    return res;
  }
  size_t n2 = n / 2;
  n2 -= n2 % 8;
  return numpy_pairwise_sum(a, n2) + numpy_pairwise_sum(a + n2, n - n2);
}

std::vector<float> normalize_speech(const std::vector<float>& x) { return normalize_speech(x.data(), x.size()); }

std::vector<float> normalize_speech(const float* x, size_t n) {
  if (n == 0) return {};
  // np.mean(float32): float32 pairwise sum (added to the identity 0), then / n.
  const float sum = 0.0f + numpy_pairwise_sum(x, n);
  const float mean = float(double(sum) / double(n));
  // np.var(float32): mean as a float32 array divided in float32, squared deviations in float32.
  const float arrmean = sum / float(n);
  std::vector<float> d(n);
  for (size_t i = 0; i < n; ++i) {
    const float t = x[i] - arrmean;
    d[i] = t * t;
  }
  const float ssq = 0.0f + numpy_pairwise_sum(d.data(), n);
  const float var = float(double(ssq) / double(n));
  // numpy 1.x: float32 scalar + Python float -> float64; sqrt in float64; the
  // array division then runs in float32 (value-based casting).
  const float denom = float(std::sqrt(double(var) + 1e-5));
  std::vector<float> out(n);
  for (size_t i = 0; i < n; ++i) out[i] = (x[i] - mean) / denom;
  return out;
}

void write_wav(const std::string& path, const std::vector<float>& samples, int sample_rate,
               bool pcm16) {
  if (sample_rate < kMinSampleRate || sample_rate > kMaxSampleRate) {
    throw FormatError(path, "cannot write audio at sample rate " + std::to_string(sample_rate));
  }
  const bool flac = lower_extension(path) == "flac";
  SF_INFO info{};
  info.samplerate = sample_rate;
  info.channels = 1;
  info.format = flac ? (SF_FORMAT_FLAC | (pcm16 ? SF_FORMAT_PCM_16 : SF_FORMAT_PCM_24))
                     : (SF_FORMAT_WAV | (pcm16 ? SF_FORMAT_PCM_16 : SF_FORMAT_FLOAT));
  if (!sf_format_check(&info)) throw FormatError(path, "libsndfile cannot write this format");
  write_file_atomic(path, [&](std::FILE* fp) {
    std::fflush(fp);
    SNDFILE* sf = sf_open_fd(fileno(fp), SFM_WRITE, &info, /*close_desc=*/0);
    if (!sf) throw FormatError(path, std::string("cannot write audio: ") + sf_strerror(nullptr));
    SndPtr guard(sf);
    sf_command(sf, SFC_SET_CLIPPING, nullptr, SF_TRUE);
    const sf_count_t n = sf_count_t(samples.size());
    if (n && sf_writef_float(sf, samples.data(), n) != n) {
      throw FormatError(path, std::string("audio write failed: ") + sf_strerror(sf));
    }
    sf_write_sync(sf);
    guard.reset();  // finalises the header
  });
}

}  // namespace codetalker::io
