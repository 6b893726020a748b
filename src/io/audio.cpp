#include "codetalker/io/audio.h"

#include <sndfile.h>
#include <soxr.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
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

std::string seconds_text(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", s);
  return buf;
}

void check_info(const std::string& path, const SF_INFO& info, double max_seconds) {
  if (info.channels <= 0) throw FormatError(path, "audio has no channels");
  if (info.samplerate < kMinSampleRate || info.samplerate > kMaxSampleRate) {
    throw FormatError(path, "unsupported sample rate " + std::to_string(info.samplerate) +
                                " Hz (allowed " + std::to_string(kMinSampleRate) + ".." +
                                std::to_string(kMaxSampleRate) + ")");
  }
  if (info.frames <= 0) throw FormatError(path, "audio file has no samples");
  const double seconds = double(info.frames) / info.samplerate;
  if (seconds > max_seconds) {
    throw AudioTooLong(path, "audio is " + seconds_text(seconds) + " s long; refusing more than " +
                                seconds_text(max_seconds) + " s");
  }
}

uint32_t le32(const unsigned char* p, bool big) {
  return big ? uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]
             : uint32_t(p[3]) << 24 | uint32_t(p[2]) << 16 | uint32_t(p[1]) << 8 | p[0];
}
uint64_t le64(const unsigned char* p) { return uint64_t(le32(p + 4, false)) << 32 | le32(p, false); }

std::string lower_extension(const std::string& path) {
  const auto dot = path.find_last_of('.');
  const auto slash = path.find_last_of('/');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string ext = path.substr(dot + 1);
  for (auto& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

}  // namespace

void throw_audio_too_long(const std::string& path, double max_seconds) {
  throw AudioTooLong(path, "audio longer than " + seconds_text(max_seconds) + " s; refusing more");
}

void check_wav_complete(const std::string& path) {
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!f) return;  // the decoders say why it cannot be read
  unsigned char head[12];
  if (std::fread(head, 1, 12, f.get()) != 12 || std::memcmp(head + 8, "WAVE", 4) != 0) return;
  const bool rf64 = std::memcmp(head, "RF64", 4) == 0 || std::memcmp(head, "BW64", 4) == 0;
  const bool big = std::memcmp(head, "RIFX", 4) == 0;
  if (!rf64 && !big && std::memcmp(head, "RIFF", 4) != 0) return;
  if (std::fseek(f.get(), 0, SEEK_END) != 0) return;
  const long end = std::ftell(f.get());
  if (end < 0) return;
  const uint64_t file_size = uint64_t(end);
  uint64_t at = 12, ds64_data = 0, byte_rate = 0;
  // The chunks up to `data` (a bounded walk: a header is a handful of chunks).
  for (int chunks = 0; chunks < 4096 && at + 8 <= file_size; ++chunks) {
    unsigned char ch[8 + 16];
    if (std::fseek(f.get(), long(at), SEEK_SET) != 0) return;
    const size_t got = std::fread(ch, 1, sizeof ch, f.get());
    if (got < 8) return;
    const uint64_t size = le32(ch + 4, big);
    const uint64_t body = at + 8;
    if (std::memcmp(ch, "ds64", 4) == 0 && got >= 8 + 16) ds64_data = le64(ch + 16);
    if (std::memcmp(ch, "fmt ", 4) == 0 && got >= 8 + 12) byte_rate = le32(ch + 16, big);
    if (std::memcmp(ch, "data", 4) == 0) {
      uint64_t promised = size;
      if (size == 0xFFFFFFFFu) {
        if (!rf64 || ds64_data == 0) return;  // a stream's "length unknown": nothing promised
        promised = ds64_data;
      }
      const uint64_t held = file_size - body;
      if (promised <= held) return;
      std::string what = "truncated: its WAV header promises " + std::to_string(promised) +
                         " bytes of audio, the file holds " + std::to_string(held);
      if (byte_rate > 0)
        what += " (" + seconds_text(double(promised) / double(byte_rate)) + " s promised, " +
                seconds_text(double(held) / double(byte_rate)) + " s present)";
      throw FormatError(path, what + "; was the copy or download interrupted?");
    }
    if (body + size > file_size)
      throw FormatError(path, "truncated: its WAV header's '" + std::string(reinterpret_cast<char*>(ch), 4) +
                                  "' chunk runs past the end of the file (no audio data follows)");
    at = body + size + (size & 1);  // chunks are padded to even sizes
  }
}

AudioInfo audio_info(const std::string& path) {
  SF_INFO info;
  SndPtr f = open_for_read(path, &info);
  return AudioInfo{info.channels, info.samplerate, int64_t(info.frames)};
}

static Audio decode_audio_file(const std::string& path, double max_seconds);

Audio read_audio(const std::string& path, double max_seconds) {
  if (!(max_seconds >= 0)) throw Error("read_audio: max_seconds must be >= 0 (0 = the " +
                                       seconds_text(kMaxAudioSeconds) + " s limit)");
  if (max_seconds == 0 || max_seconds > kMaxAudioSeconds) max_seconds = kMaxAudioSeconds;
  return guard_reading(path, [&] { return decode_audio_file(path, max_seconds); });
}

static Audio decode_audio_file(const std::string& path, double max_seconds) {
  if (::access(path.c_str(), F_OK) != 0) throw FormatError(path, "audio file does not exist");
  check_wav_complete(path);
  SF_INFO info{};
  SndPtr f(sf_open(path.c_str(), SFM_READ, &info));
  if (!f) {
    // Not a libsndfile format (M4A/AAC, Opus in WebM, a video's audio track, ...): FFmpeg's libraries.
    std::string sndfile_error = sf_strerror(nullptr);
    if (!sndfile_error.empty() && sndfile_error.back() == '.') sndfile_error.pop_back();
    try {
      MediaReadOptions mo;
      mo.max_seconds = max_seconds;
      MediaAudio m = read_media_audio(path, mo);
      return Audio{std::move(m.samples), m.sample_rate};
    } catch (const AudioTooLong&) {
      throw;  // FFmpeg decoded it: the limit is the reason
    } catch (const FormatError& e) {
      std::string why = e.what();  // "<path>: <reason>"
      if (why.rfind(path + ": ", 0) == 0) why = why.substr(path.size() + 2);
      throw FormatError(path, "cannot decode audio (libsndfile: " + sndfile_error + "; FFmpeg: " + why + ")");
    }
  }
  check_info(path, info, max_seconds);
  const int ch = info.channels;
  Audio out;
  out.sample_rate = info.samplerate;
  // A header may promise hours (a FLAC's STREAMINFO): reserve no more than a minute at
  // that rate up front; a longer clip grows as it decodes.
  out.samples.reserve(std::min<size_t>(size_t(info.frames), size_t(60) * size_t(info.samplerate)));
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
    if (double(out.samples.size()) > max_seconds * info.samplerate) throw_audio_too_long(path, max_seconds);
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

Audio load_speech_16k(const std::string& path, double max_seconds) {
  Audio a = read_audio(path, max_seconds);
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
