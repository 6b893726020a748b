#include <gtest/gtest.h>
#include <sndfile.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/media.h"
#include "test_support.h"

using namespace codetalker;
using namespace codetalker::io;

namespace {

// Minimal reader for little-endian float32 1-D .npy files (test only).
std::vector<float> read_npy_f32(const std::string& path) {
  const std::vector<uint8_t> b = read_file(path);
  EXPECT_GE(b.size(), 10u);
  EXPECT_EQ(std::memcmp(b.data(), "\x93NUMPY", 6), 0);
  const size_t hlen = b[6] == 1 ? size_t(b[8] | (b[9] << 8)) : size_t(b[8] | (b[9] << 8) | (b[10] << 16));
  const size_t off = (b[6] == 1 ? 10 : 12) + hlen;
  const std::string header(reinterpret_cast<const char*>(b.data()) + (b[6] == 1 ? 10 : 12), hlen);
  EXPECT_NE(header.find("'<f4'"), std::string::npos) << header;
  std::vector<float> v((b.size() - off) / 4);
  std::memcpy(v.data(), b.data() + off, v.size() * 4);
  return v;
}

std::vector<float> sine(double freq, int rate, double seconds, double amp) {
  std::vector<float> s(size_t(seconds * rate));
  for (size_t i = 0; i < s.size(); ++i) s[i] = float(amp * std::sin(2 * M_PI * freq * double(i) / rate));
  return s;
}

// Amplitude of the best-matching sinusoid near `freq` (least squares on sin/cos).
double tone_amplitude(const std::vector<float>& s, double freq, int rate, size_t skip) {
  double c = 0, si = 0;
  size_t n = 0;
  for (size_t i = skip; i + skip < s.size(); ++i, ++n) {
    const double ph = 2 * M_PI * freq * double(i) / rate;
    c += s[i] * std::cos(ph);
    si += s[i] * std::sin(ph);
  }
  return 2.0 * std::sqrt(c * c + si * si) / double(n);
}

std::string write_text(const std::string& dir, const std::string& name, const std::string& body) {
  const std::string p = dir + "/" + name;
  std::ofstream(p, std::ios::binary) << body;
  return p;
}

void expect_format_error_naming(const std::string& path) {
  try {
    read_audio(path);
    ADD_FAILURE() << "no error for " << path;
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
}

}  // namespace

TEST(Audio, StereoDemoWavIsAveragedAndResampled) {
  CT_REQUIRE_SHARED(p, "data/Doubiiu+CodeTalker/demo/wav/man.wav");
  const AudioInfo info = audio_info(p);
  EXPECT_EQ(info.channels, 2);
  EXPECT_EQ(info.sample_rate, 44100);
  EXPECT_EQ(info.frames, 559776);
  const Audio a = read_audio(p);
  EXPECT_EQ(a.sample_rate, 44100);
  ASSERT_EQ(a.samples.size(), 559776u);
  // Mono = mean of the two channels.
  SF_INFO si{};
  SNDFILE* f = sf_open(p.c_str(), SFM_READ, &si);
  ASSERT_NE(f, nullptr);
  std::vector<float> st(size_t(si.frames) * 2);
  sf_readf_float(f, st.data(), si.frames);
  sf_close(f);
  for (size_t i = 0; i < a.samples.size(); i += 997) EXPECT_EQ(a.samples[i], (st[2 * i] + st[2 * i + 1]) / 2.0f);
  const Audio s = load_speech_16k(p);
  EXPECT_EQ(s.sample_rate, 16000);
  EXPECT_EQ(s.samples.size(), size_t(std::ceil(559776.0 * 16000.0 / 44100.0)));
  EXPECT_NEAR(double(s.samples.size()), 559776.0 / 44100.0 * 16000.0, 1.0);
}

TEST(Audio, VocaClipsAt22kResampleTo16k) {
  for (const char* rel : {"data/TimoBolkart+voca/audio/test_sentence.wav",
                          "data/tbesnier+ScanTalk/branch-federico/FaceTalk_170725_00137_TA_sentence01.wav"}) {
    CT_REQUIRE_SHARED(p, rel);
    const Audio a = read_audio(p);
    EXPECT_EQ(a.sample_rate, 22000) << rel;
    const Audio s = load_speech_16k(p);
    EXPECT_EQ(s.samples.size(), size_t(std::ceil(double(a.samples.size()) * 16000.0 / 22000.0))) << rel;
    // Energy is preserved by resampling speech (band-limited well below 8 kHz).
    double e1 = 0, e2 = 0;
    for (float v : a.samples) e1 += double(v) * v;
    for (float v : s.samples) e2 += double(v) * v;
    EXPECT_NEAR(e2 / s.samples.size(), e1 / a.samples.size(), 0.05 * e1 / a.samples.size()) << rel;
  }
}

TEST(Audio, FaceFormerClips) {
  CT_REQUIRE_SHARED(p44, "data/EvelynFan+FaceFormer/demo/wav/test.wav");
  const Audio a = read_audio(p44);
  EXPECT_EQ(a.sample_rate, 44100);
  EXPECT_EQ(a.samples.size(), 507904u);
  EXPECT_EQ(load_speech_16k(p44).samples.size(), size_t(std::ceil(507904.0 * 16000 / 44100)));
  for (const char* rel : {"data/EvelynFan+FaceFormer/pull-68/demo/wav/resampled/sr16000/test.wav",
                          "data/EvelynFan+FaceFormer/pull-68/demo/wav/resampled/sr16000/test_shortened_1_second.wav",
                          "data/EvelynFan+FaceFormer/pull-68/demo/wav/resampled/sr16000/test_shortened_2_second.wav"}) {
    CT_REQUIRE_SHARED(p, rel);
    const Audio r = read_audio(p);
    EXPECT_EQ(r.sample_rate, 16000);
    const Audio s = load_speech_16k(p);
    EXPECT_EQ(s.samples, r.samples) << "16k -> 16k must be the identity: " << rel;
  }
}

TEST(Audio, GoldenSpeechAndNormalisation) {
  CT_REQUIRE_SHARED(wav, "golden/golden-tiny-100/vocaset/input/speech.wav");
  CT_REQUIRE_SHARED(raw_p, "golden/golden-tiny-100/vocaset/input/audio_raw.npy");
  CT_REQUIRE_SHARED(in_p, "golden/golden-tiny-100/vocaset/input/audio_input.npy");
  const Audio a = load_speech_16k(wav);
  const std::vector<float> raw = read_npy_f32(raw_p);
  ASSERT_EQ(a.samples.size(), raw.size());
  EXPECT_EQ(a.samples, raw);
  const std::vector<float> want = read_npy_f32(in_p);
  const std::vector<float> got = normalize_speech(raw);
  ASSERT_EQ(got.size(), want.size());
  float maxdiff = 0;
  size_t exact = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    maxdiff = std::max(maxdiff, std::fabs(got[i] - want[i]));
    exact += got[i] == want[i];
  }
  EXPECT_LE(maxdiff, 1e-6f);
  EXPECT_EQ(exact, got.size()) << "numpy-float32 emulation should be bit exact; max diff " << maxdiff;
}

TEST(Audio, NormalisationBasics) {
  EXPECT_TRUE(normalize_speech({}).empty());
  const std::vector<float> c(100, 0.25f);
  for (float v : normalize_speech(c)) EXPECT_EQ(v, 0.0f);
  std::vector<float> x = sine(3.0, 1000, 1.0, 0.5);
  const std::vector<float> y = normalize_speech(x);
  double m = 0, v = 0;
  for (float t : y) m += t;
  m /= double(y.size());
  for (float t : y) v += (t - m) * (t - m);
  v /= double(y.size());
  EXPECT_NEAR(m, 0.0, 1e-6);
  EXPECT_NEAR(v, 0.125 / (0.125 + 1e-5), 1e-4);
  // Pairwise sum equals numpy's for small counts (sequential below 8).
  const float s3[3] = {1.0f, 2.0f, 3.0f};
  EXPECT_EQ(numpy_pairwise_sum(s3, 3), 6.0f);
}

TEST(Audio, ResampleSineKeepsFrequencyAndAmplitude) {
  const std::vector<float> x = sine(1000.0, 44100, 2.0, 0.5);
  const std::vector<float> y = resample(x, 44100, 16000);
  EXPECT_EQ(y.size(), size_t(std::ceil(x.size() * 16000.0 / 44100.0)));
  const size_t skip = 400;
  // Zero crossings over the steady part: 2 per period.
  size_t zc = 0;
  for (size_t i = skip + 1; i + skip < y.size(); ++i) zc += (y[i - 1] < 0) != (y[i] < 0);
  const double secs = double(y.size() - 2 * skip) / 16000.0;
  EXPECT_NEAR(double(zc) / secs / 2.0, 1000.0, 10.0);
  EXPECT_NEAR(tone_amplitude(y, 1000.0, 16000, skip), 0.5, 0.005);
  EXPECT_LT(tone_amplitude(y, 1100.0, 16000, skip), 0.01);  // the peak is at 1 kHz
  EXPECT_EQ(resample(x, 44100, 44100), x);
  EXPECT_THROW(resample(x, 0, 16000), Error);
}

TEST(Audio, WriteAndReadBack) {
  const std::string dir = test::temp_dir("audio_rw");
  const std::vector<float> x = sine(440.0, 16000, 0.5, 0.8);
  write_wav(dir + "/f32.wav", x, 16000, /*pcm16=*/false);
  Audio a = read_audio(dir + "/f32.wav");
  EXPECT_EQ(a.sample_rate, 16000);
  EXPECT_EQ(a.samples, x);
  write_wav(dir + "/p16.wav", x, 16000);
  a = read_audio(dir + "/p16.wav");
  ASSERT_EQ(a.samples.size(), x.size());
  for (size_t i = 0; i < x.size(); ++i) ASSERT_NEAR(a.samples[i], x[i], 1.0 / 32768);
  write_wav(dir + "/p16.flac", x, 22050);
  EXPECT_EQ(audio_info(dir + "/p16.flac").sample_rate, 22050);
  const Audio fl = read_audio(dir + "/p16.flac");
  ASSERT_EQ(fl.samples.size(), x.size());
  for (size_t i = 0; i < x.size(); ++i) ASSERT_NEAR(fl.samples[i], x[i], 1.0 / 32768);
  write_wav(dir + "/p24.flac", x, 16000, false);
  const Audio f24 = read_audio(dir + "/p24.flac");
  for (size_t i = 0; i < x.size(); ++i) ASSERT_NEAR(f24.samples[i], x[i], 1.0 / 8388608 * 2);
  // Clipping instead of wrap-around.
  write_wav(dir + "/clip.wav", {2.0f, -2.0f}, 16000);
  a = read_audio(dir + "/clip.wav");
  EXPECT_GT(a.samples[0], 0.99f);
  EXPECT_LT(a.samples[1], -0.99f);
  EXPECT_THROW(write_wav(dir + "/bad.wav", x, 0), FormatError);
}

TEST(Audio, MultichannelFlacIsAveraged) {
  const std::string dir = test::temp_dir("audio_mc");
  const std::string p = dir + "/three.flac";
  SF_INFO info{};
  info.samplerate = 16000;
  info.channels = 3;
  info.format = SF_FORMAT_FLAC | SF_FORMAT_PCM_16;
  SNDFILE* f = sf_open(p.c_str(), SFM_WRITE, &info);
  ASSERT_NE(f, nullptr);
  std::vector<float> fr = {0.25f, 0.5f, -0.125f, 0.0f, 0.75f, 0.75f};
  sf_writef_float(f, fr.data(), 2);
  sf_close(f);
  const Audio a = read_audio(p);
  ASSERT_EQ(a.samples.size(), 2u);
  EXPECT_NEAR(a.samples[0], 0.625f / 3, 1e-4);  // PCM16 quantisation
  EXPECT_NEAR(a.samples[1], 0.5f, 1e-4);
}

TEST(Audio, BadFilesNameThePath) {
  const std::string dir = test::temp_dir("audio_bad");
  expect_format_error_naming(dir + "/missing.wav");
  expect_format_error_naming(write_text(dir, "empty.wav", ""));
  expect_format_error_naming(write_text(dir, "text.wav", "this is not audio at all, just some text\n"));
  expect_format_error_naming(write_text(dir, "trunc.wav", std::string("RIFF\x24\x08\x00\x00WAVEfmt ", 16)));
  // A valid header with zero frames.
  write_wav(dir + "/zero.wav", {}, 16000);
  expect_format_error_naming(dir + "/zero.wav");
  // An absurd sample rate (written with libsndfile directly).
  SF_INFO info{};
  info.samplerate = 100;
  info.channels = 1;
  info.format = SF_FORMAT_WAV | SF_FORMAT_PCM_16;
  const std::string low = dir + "/low.wav";
  SNDFILE* f = sf_open(low.c_str(), SFM_WRITE, &info);
  ASSERT_NE(f, nullptr);
  const float z[4] = {0, 0, 0, 0};
  sf_writef_float(f, z, 4);
  sf_close(f);
  try {
    read_audio(low);
    ADD_FAILURE();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("sample rate 100"), std::string::npos) << e.what();
  }
}

namespace {

// A speech-like test signal: a few harmonics with a slow vibrato, stereo with different channels.
std::vector<int16_t> voiced_stereo(int rate, double seconds) {
  std::vector<int16_t> s(size_t(seconds * rate) * 2);
  for (size_t i = 0; i < s.size() / 2; ++i) {
    const double t = double(i) / rate;
    const double f0 = 140 + 20 * std::sin(2 * M_PI * 3 * t);
    double v = 0;
    for (int h = 1; h <= 5; ++h) v += std::sin(2 * M_PI * f0 * h * t) / h;
    s[2 * i] = int16_t(std::lround(6000 * v));
    s[2 * i + 1] = int16_t(std::lround(3000 * v + 2000 * std::sin(2 * M_PI * 523 * t)));
  }
  return s;
}

// Signal-to-error ratio (dB) of `got` against `want` at the best lag in [-max_lag, max_lag]
// (lossy codecs may shift the signal by their priming samples).
double best_snr_db(const std::vector<float>& want, const std::vector<float>& got, int max_lag) {
  double best = -1e9;
  for (int lag = -max_lag; lag <= max_lag; ++lag) {
    double sig = 0, err = 0;
    for (size_t i = 2000; i + 2000 < want.size(); ++i) {
      const long j = long(i) + lag;
      if (j < 0 || size_t(j) >= got.size()) continue;
      sig += double(want[i]) * want[i];
      err += (double(got[size_t(j)]) - want[i]) * (double(got[size_t(j)]) - want[i]);
    }
    if (sig > 0 && err > 0) best = std::max(best, 10 * std::log10(sig / err));
    if (err == 0 && sig > 0) return 200;
  }
  return best;
}

}  // namespace

// What people record: each container is made here with FFmpeg's encoders from the same
// samples as a WAV, decoded by read_audio, and compared with the WAV's decoding.
TEST(Audio, ReadsTheContainersUsersHave) {
  const std::string dir = test::temp_dir("audio_media");
  const int rate = 44100;
  const auto pcm = voiced_stereo(rate, 1.5);
  write_media_audio(dir + "/ref.wav", pcm, 2, rate, "pcm_s16le");
  const Audio ref = read_audio(dir + "/ref.wav");  // libsndfile
  ASSERT_EQ(ref.samples.size(), pcm.size() / 2);
  struct Case {
    const char* file;
    const char* codec;
    int rate;
    bool lossless;
  };
  const Case cases[] = {
      {"speech.m4a", "aac", rate, false},       {"speech.aac.mp4", "aac", rate, false},
      {"speech.webm", "libopus", 48000, false}, {"speech.opus.mkv", "libopus", 48000, false},
      {"speech.mp3", "libmp3lame", rate, false}, {"speech.flac.mkv", "flac", rate, true},
      {"speech.pcm.mov", "pcm_s16le", rate, true},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.file);
    std::vector<int16_t> in = pcm;
    std::vector<float> want = ref.samples;
    if (c.rate != rate) {  // opus takes 48 kHz: feed it the WAV resampled, compare at 48 kHz
      std::vector<float> l(pcm.size() / 2), r(pcm.size() / 2);
      for (size_t i = 0; i < l.size(); ++i) l[i] = pcm[2 * i] / 32768.f, r[i] = pcm[2 * i + 1] / 32768.f;
      l = resample(l, rate, c.rate);
      r = resample(r, rate, c.rate);
      in.assign(l.size() * 2, 0);
      for (size_t i = 0; i < l.size(); ++i)
        in[2 * i] = int16_t(std::lround(l[i] * 32767)), in[2 * i + 1] = int16_t(std::lround(r[i] * 32767));
      want = resample(ref.samples, rate, c.rate);
    }
    write_media_audio(dir + "/" + c.file, in, 2, c.rate, c.codec);
    const Audio a = read_audio(dir + "/" + c.file);
    EXPECT_EQ(a.sample_rate, c.rate);
    if (c.lossless) {
      EXPECT_EQ(a.samples, want);  // channels averaged exactly as for the WAV
    } else {
      EXPECT_NEAR(double(a.samples.size()), double(want.size()), 0.05 * c.rate);
      EXPECT_GT(best_snr_db(want, a.samples, 3000), 12.0);
    }
  }
}

namespace {

// FLV audio tags of raw PCM (s16le), each tag with its own rate and channel count, as FLV
// allows: SoundFormat 3, SoundRate (0..3: 5.5/11/22/44 kHz), 16-bit, mono or stereo.
void append_flv_pcm_tag(std::vector<uint8_t>* flv, uint32_t ms, int rate_code, bool stereo, const std::vector<int16_t>& pcm) {
  std::vector<uint8_t> data = {uint8_t(3 << 4 | rate_code << 2 | 1 << 1 | (stereo ? 1 : 0))};
  for (int16_t v : pcm) data.push_back(uint8_t(v & 0xff)), data.push_back(uint8_t((v >> 8) & 0xff));
  const size_t start = flv->size();
  const uint32_t n = uint32_t(data.size());
  const uint8_t head[11] = {8, uint8_t(n >> 16), uint8_t(n >> 8), uint8_t(n), uint8_t(ms >> 16), uint8_t(ms >> 8), uint8_t(ms), uint8_t(ms >> 24), 0, 0, 0};
  flv->insert(flv->end(), head, head + 11);
  flv->insert(flv->end(), data.begin(), data.end());
  const uint32_t tag = uint32_t(flv->size() - start);
  const uint8_t prev[4] = {uint8_t(tag >> 24), uint8_t(tag >> 16), uint8_t(tag >> 8), uint8_t(tag)};
  flv->insert(flv->end(), prev, prev + 4);
}

}  // namespace

// A stream whose sample rate changes between frames (FLV tags: 44.1 kHz, then 22.05 kHz, as
// a recording spliced from two sources is): each part resampled from its own rate, the
// whole at the first part's rate. (FFmpeg hands FLV PCM's channel changes on as the first
// layout, so the channels stay 2 here; a decoder that reports a new layout gets the same
// treatment.)
TEST(Audio, MediaStreamChangingRateMidway) {
  const std::string dir = test::temp_dir("audio_media_change");
  const auto first = voiced_stereo(44100, 1.0);
  const auto second = voiced_stereo(22050, 1.0);
  std::vector<uint8_t> flv = {'F', 'L', 'V', 1, 4, 0, 0, 0, 9, 0, 0, 0, 0};
  uint32_t ms = 0;
  for (size_t at = 0; at < first.size(); at += 2048, ms += 23)
    append_flv_pcm_tag(&flv, ms, 3, true, std::vector<int16_t>(first.begin() + long(at), first.begin() + long(std::min(first.size(), at + 2048))));
  for (size_t at = 0; at < second.size(); at += 1024, ms += 23)
    append_flv_pcm_tag(&flv, ms, 2, true, std::vector<int16_t>(second.begin() + long(at), second.begin() + long(std::min(second.size(), at + 1024))));
  write_file_atomic(dir + "/change.flv", flv.data(), flv.size());
  const Audio a = read_audio(dir + "/change.flv");
  EXPECT_EQ(a.sample_rate, 44100);
  EXPECT_NEAR(double(a.samples.size()) / 44100, 2.0, 0.01);
  // The first second is the first part averaged; the second the second part at 44.1 kHz.
  const auto mono = [](const std::vector<int16_t>& s) {
    std::vector<float> m(s.size() / 2);
    for (size_t i = 0; i < m.size(); ++i) m[i] = (float(s[2 * i]) / 32768.f + float(s[2 * i + 1]) / 32768.f) / 2;
    return m;
  };
  const std::vector<float> want1 = mono(first), want2 = resample(mono(second), 22050, 44100);
  ASSERT_GT(a.samples.size(), want1.size() + 10000);
  EXPECT_GT(best_snr_db(want1, std::vector<float>(a.samples.begin(), a.samples.begin() + long(want1.size())), 100), 40.0);
  EXPECT_GT(best_snr_db(want2, std::vector<float>(a.samples.begin() + long(want1.size()), a.samples.end()), 3000), 20.0);
}

TEST(Audio, MediaReaderRefusesWhatItMustNotOpen) {
  const std::string dir = test::temp_dir("audio_media_bad");
  const auto pcm = voiced_stereo(16000, 0.5);
  write_media_audio(dir + "/a.mkv", pcm, 2, 16000, "flac");
  // Restricted to one demuxer: a Matroska file is not FLV.
  MediaReadOptions flv_only;
  flv_only.demuxer = "flv";
  EXPECT_THROW(read_media_audio(dir + "/a.mkv", flv_only), FormatError);
  // A playlist/concat list naming other files is not a container we open.
  std::ofstream(dir + "/list.m3u8") << "#EXTM3U\n#EXTINF:1,\nfile:" << dir << "/a.mkv\n";
  std::ofstream(dir + "/list.ffconcat") << "ffconcat version 1.0\nfile 'a.mkv'\n";
  for (const char* f : {"list.m3u8", "list.ffconcat"}) {
    try {
      read_audio(dir + "/" + f);
      ADD_FAILURE() << f << " was read";
    } catch (const FormatError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(f), std::string::npos) << what;
      EXPECT_NE(what.find("libsndfile"), std::string::npos) << what;
      EXPECT_NE(what.find("FFmpeg"), std::string::npos) << what;
    }
  }
  // A name that looks like a URL is a file name.
  EXPECT_THROW(read_media_audio("http://127.0.0.1:1/x.mp3"), FormatError);
  // Longer than allowed.
  MediaReadOptions short_only;
  short_only.max_seconds = 0.25;
  EXPECT_THROW(read_media_audio(dir + "/a.mkv", short_only), FormatError);
  // A video container with no audio stream.
  write_text(dir, "junk.mp4", std::string("\0\0\0\x18" "ftypisom\0\0\0\0isom", 20));
  EXPECT_THROW(read_audio(dir + "/junk.mp4"), FormatError);
}

namespace {

// The first `bytes` bytes of `from`, as `to`: a copy or download interrupted.
void copy_prefix(const std::string& from, const std::string& to, size_t bytes) {
  std::vector<uint8_t> b = read_file(from);
  ASSERT_GT(b.size(), bytes);
  std::ofstream(to, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), std::streamsize(bytes));
}

void expect_truncated(const std::string& path, const std::function<void()>& read) {
  try {
    read();
    ADD_FAILURE() << path << " was read";
  } catch (const FormatError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(path), std::string::npos) << what;
    EXPECT_NE(what.find("truncated"), std::string::npos) << what;
  }
}

}  // namespace

// A WAV whose header promises more than the file holds is an error naming the file, whatever
// its sample format and whichever decoder reads it (libsndfile, or FFmpeg directly).
TEST(Audio, WavCutShortIsAnErrorNamingTheFile) {
  const std::string dir = test::temp_dir("audio_cut");
  const std::vector<float> s = sine(220, 16000, 1.0, 0.5);
  struct Case {
    const char* name;
    int format;
  };
  for (const Case& c : {Case{"pcm16.wav", SF_FORMAT_WAV | SF_FORMAT_PCM_16}, Case{"pcm24.wav", SF_FORMAT_WAV | SF_FORMAT_PCM_24},
                        Case{"float.wav", SF_FORMAT_WAV | SF_FORMAT_FLOAT}, Case{"ulaw.wav", SF_FORMAT_WAV | SF_FORMAT_ULAW},
                        Case{"rf64.wav", SF_FORMAT_RF64 | SF_FORMAT_PCM_16},
                        Case{"wavex.wav", SF_FORMAT_WAVEX | SF_FORMAT_PCM_16}}) {
    SCOPED_TRACE(c.name);
    const std::string whole = dir + "/" + c.name, cut = dir + "/cut-" + c.name;
    SF_INFO info{};
    info.samplerate = 16000;
    info.channels = 1;
    info.format = c.format;
    SNDFILE* f = sf_open(whole.c_str(), SFM_WRITE, &info);
    ASSERT_NE(f, nullptr) << sf_strerror(nullptr);
    if (c.format & SF_FORMAT_RF64) sf_command(f, SFC_RF64_AUTO_DOWNGRADE, nullptr, SF_FALSE);
    sf_writef_float(f, s.data(), sf_count_t(s.size()));
    sf_close(f);
    EXPECT_EQ(read_audio(whole).samples.size(), s.size());  // the whole file reads
    EXPECT_NO_THROW(check_wav_complete(whole));
    copy_prefix(whole, cut, 3000);
    expect_truncated(cut, [&] { read_audio(cut); });
    expect_truncated(cut, [&] { load_speech_16k(cut); });
  }
  // FFmpeg's reader on its own (WAVs it wrote).
  write_media_audio(dir + "/ff.wav", voiced_stereo(16000, 0.5), 2, 16000, "pcm_s16le");
  EXPECT_NO_THROW(read_media_audio(dir + "/ff.wav"));
  copy_prefix(dir + "/ff.wav", dir + "/ff-cut.wav", 5000);
  expect_truncated(dir + "/ff-cut.wav", [&] { read_media_audio(dir + "/ff-cut.wav"); });
  // A chunk before the data that runs past the end.
  write_text(dir, "list.wav", std::string("RIFF\x24\x08\x00\x00WAVELIST\x00\x10\x00\x00" "abcd", 24));
  expect_truncated(dir + "/list.wav", [&] { read_audio(dir + "/list.wav"); });
  // Other formats pass the check untouched.
  write_wav(dir + "/a.flac", s, 16000);
  EXPECT_NO_THROW(check_wav_complete(dir + "/a.flac"));
}

// max_seconds: longer audio is refused (from the header where it tells, else while decoding).
TEST(Audio, MaxSecondsRefusesLongerAudio) {
  const std::string dir = test::temp_dir("audio_max");
  const std::vector<float> s = sine(220, 16000, 0.5, 0.5);
  write_wav(dir + "/half.wav", s, 16000);
  write_media_audio(dir + "/half.m4a", voiced_stereo(16000, 0.5), 2, 16000, "aac");
  for (const char* name : {"half.wav", "half.m4a"}) {
    SCOPED_TRACE(name);
    const std::string p = dir + "/" + name;
    EXPECT_NO_THROW(read_audio(p, 1.0));
    try {
      read_audio(p, 0.25);
      ADD_FAILURE() << "no error";
    } catch (const FormatError& e) {
      EXPECT_NE(std::string(e.what()).find(p + ": audio"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("0.25 s"), std::string::npos) << e.what();
    }
    EXPECT_THROW(load_speech_16k(p, 0.25), FormatError);
  }
  EXPECT_THROW(read_audio(dir + "/half.wav", -1), Error);
}
