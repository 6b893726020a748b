// BIWI preparation: .vl frames (plain and in tar/tgz archives), OBJ templates
// and FLV audio made here with FFmpeg; outputs checked numerically and by bytes.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>

#include "codetalker/data/prepare.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

namespace ct = codetalker;
namespace io = codetalker::io;
namespace data = codetalker::data;
using data::PrepareOptions;
using data::PrepareReport;

namespace {

// A closed, irregular octahedron (6 vertices, 8 faces).
const std::vector<double> kBase = {1.0, 0.1, 0.2, -0.9, 0.0, 0.1, 0.05, 1.2, -0.1,
                                   0.1, -1.1, 0.0, 0.0, 0.2, 0.8, -0.1, 0.0, -1.3};
const std::vector<int32_t> kFaces = {0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5};

bool exists(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0;
}

void mkdir_p(const std::string& p) { ASSERT_EQ(0, ct::test::run_command("mkdir -p '" + p + "'")); }

// Frame t of a sequence: the base deformed a little, scaled and moved.
std::vector<float> frame_xyz(int t, double scale = 1.0) {
  std::vector<float> v(kBase.size());
  for (size_t i = 0; i < kBase.size(); ++i)
    v[i] = float(scale * (kBase[i] + 0.01 * t * double(i % 5)) + 3.0 * double(i % 3) + 0.5 * t);
  return v;
}

void write_vl(const std::string& path, const std::vector<float>& xyz, int header = 4) {
  const auto b = data::vl_bytes(xyz, header);
  io::write_file_atomic(path, b.data(), b.size());
}

void write_obj(const std::string& path, const std::vector<double>& xyz) {
  std::ofstream o(path);
  o.precision(9);
  for (size_t i = 0; i < xyz.size(); i += 3) o << "v " << xyz[i] << " " << xyz[i + 1] << " " << xyz[i + 2] << "\n";
  for (size_t f = 0; f < kFaces.size(); f += 3)
    o << "f " << kFaces[f] + 1 << " " << kFaces[f + 1] + 1 << " " << kFaces[f + 2] + 1 << "\n";
}

std::vector<int16_t> tone(int frames, int channels, int rate) {
  std::vector<int16_t> s(size_t(frames) * size_t(channels));
  for (int i = 0; i < frames; ++i)
    for (int c = 0; c < channels; ++c)
      s[size_t(i * channels + c)] = int16_t(8000.0 * std::sin(2 * M_PI * 440.0 * i / rate) + 100 * c);
  return s;
}

// Independent normalisation (no shared code with the library beyond nothing).
std::vector<double> expected_normalised(const std::vector<float>& raw) {
  std::vector<double> v(raw.begin(), raw.end());
  const size_t V = v.size() / 3;
  double m[3] = {0, 0, 0};
  for (size_t i = 0; i < V; ++i) {
    v[3 * i + 1] *= -1;
    v[3 * i + 2] *= -1;
    for (int k = 0; k < 3; ++k) m[k] += v[3 * i + size_t(k)] / double(V);
  }
  for (size_t i = 0; i < V; ++i)
    for (int k = 0; k < 3; ++k) v[3 * i + size_t(k)] -= m[k];
  double area = 0;
  for (size_t f = 0; f < kFaces.size(); f += 3) {
    const double* a = &v[size_t(kFaces[f]) * 3];
    const double* b = &v[size_t(kFaces[f + 1]) * 3];
    const double* c = &v[size_t(kFaces[f + 2]) * 3];
    const double cx = (b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1]);
    const double cy = (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2]);
    const double cz = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    area += 0.5 * std::sqrt(cx * cx + cy * cy + cz * cz);
  }
  for (double& x : v) x /= std::sqrt(area);
  return v;
}

// Raw BIWI: F1/e01 as a folder of 3 frames (4-byte headers), F1/e02 as a .tgz of
// 2 frames (8-byte headers, inside a subfolder), M1/e01 as a .tar of 2 frames;
// videos for F1_e01 (mono 44.1 kHz PCM) and F1_e02 (stereo 22.05 kHz), M1_e01 none.
struct Raw {
  std::string dir;
  std::vector<int16_t> audio1;
};

Raw make_raw(const std::string& name) {
  Raw r;
  r.dir = ct::test::temp_dir(name);
  const std::string f = r.dir + "/faces";
  mkdir_p(f + "/F1/e01");
  mkdir_p(r.dir + "/stage/e02/F1_e02");
  mkdir_p(r.dir + "/stage/M1");
  mkdir_p(f + "/M1");
  mkdir_p(r.dir + "/rigid_scans");
  mkdir_p(r.dir + "/videos");
  for (int t = 0; t < 3; ++t) write_vl(f + "/F1/e01/frame_00" + std::to_string(t + 1) + ".vl", frame_xyz(t));
  for (int t = 0; t < 2; ++t) write_vl(r.dir + "/stage/e02/F1_e02/frame_" + std::to_string(t) + ".vl", frame_xyz(t, 2.0), 8);
  for (int t = 0; t < 2; ++t) write_vl(r.dir + "/stage/M1/f" + std::to_string(t) + ".vl", frame_xyz(t + 5));
  EXPECT_EQ(0, ct::test::run_command("cd '" + r.dir + "/stage/e02' && tar czf '" + f + "/F1/e02.tgz' F1_e02"));
  EXPECT_EQ(0, ct::test::run_command("cd '" + r.dir + "/stage/M1' && tar cf '" + f + "/M1/e01.tar' f0.vl f1.vl"));
  write_obj(r.dir + "/rigid_scans/F1.obj", kBase);
  std::vector<double> m1 = kBase;
  for (double& x : m1) x *= 1.5;
  write_obj(r.dir + "/rigid_scans/M1.obj", m1);
  r.audio1 = tone(4410, 1, 44100);
  data::write_audio_flv(r.dir + "/videos/F1_e01.flv", r.audio1, 1, 44100);
  data::write_audio_flv(r.dir + "/videos/F1_e02.flv", tone(2205, 2, 22050), 2, 22050);
  return r;
}

PrepareOptions quiet() {
  PrepareOptions o;
  o.quiet = true;
  return o;
}

std::string issue_text(const PrepareReport& r) { return r.summary(); }

}  // namespace

TEST(PrepareVl, HeaderWidthFromFileSize) {
  const std::vector<float> xyz = {1, 2, 3, 4, 5, 6};
  for (int h : {4, 8}) {
    const auto b = data::vl_bytes(xyz, h);
    ASSERT_EQ(b.size(), size_t(h) + 24);
    const data::VlFrame f = data::parse_vl(b.data(), b.size(), "x.vl");
    EXPECT_EQ(f.header_bytes, h);
    EXPECT_EQ(f.num_vertices, 2);
    EXPECT_EQ(f.xyz, xyz);
  }
  auto b = data::vl_bytes(xyz, 4);
  b.push_back(0);  // one stray byte: neither width fits
  try {
    data::parse_vl(b.data(), b.size(), "bad.vl");
    FAIL();
  } catch (const ct::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.vl: vertex count header (2 as 4 bytes"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("file size of 29 bytes"), std::string::npos) << e.what();
  }
  b = data::vl_bytes(xyz, 4);
  b[0] = 3;  // claims 3 vertices, holds 2
  EXPECT_THROW(data::parse_vl(b.data(), b.size(), "c.vl"), ct::FormatError);
  const uint8_t tiny[3] = {0, 0, 0};
  EXPECT_THROW(data::parse_vl(tiny, 3, "t.vl"), ct::FormatError);
  const auto empty = data::vl_bytes({}, 4);
  EXPECT_THROW(data::parse_vl(empty.data(), empty.size(), "e.vl"), ct::FormatError);
  auto nan = data::vl_bytes({1, NAN, 3}, 4);
  EXPECT_THROW(data::parse_vl(nan.data(), nan.size(), "n.vl"), ct::FormatError);
}

TEST(PrepareVl, FrameNumbers) {
  EXPECT_EQ(data::vl_frame_number("frame_0012.vl"), 12);
  EXPECT_EQ(data::vl_frame_number("dir/7/f3.vl"), 3);
  EXPECT_EQ(data::vl_frame_number("001.vl"), 1);
  EXPECT_EQ(data::vl_frame_number("frame.vl"), -1);
}

TEST(PrepareBiwiGeometry, NormalisationClosedForm) {
  // Unit square in the z=0 plane (two triangles, area 1) shifted by (1,2,3):
  // rotation negates y,z; centring removes the mean; area 1 -> no scaling.
  std::vector<double> sq = {1, 2, 3, 2, 2, 3, 2, 3, 3, 1, 3, 3};
  const std::vector<int32_t> f = {0, 1, 2, 0, 2, 3};
  EXPECT_NEAR(data::surface_area(sq, f), 1.0, 1e-15);
  data::normalise_biwi_mesh(sq, f);
  const std::vector<double> want = {-0.5, 0.5, 0, 0.5, 0.5, 0, 0.5, -0.5, 0, -0.5, -0.5, 0};
  for (size_t i = 0; i < want.size(); ++i) EXPECT_NEAR(sq[i], want[i], 1e-15) << i;
  // Scaling by 4 (area 16) is undone exactly: the result is scale and translation invariant.
  std::vector<double> a(kBase), b(kBase);
  for (size_t i = 0; i < b.size(); ++i) b[i] = 4.0 * b[i] + double(i % 3) * 7.0;
  data::normalise_biwi_mesh(a, kFaces);
  data::normalise_biwi_mesh(b, kFaces);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 1e-12);
  EXPECT_NEAR(data::surface_area(a, kFaces), 1.0, 1e-12);
  std::vector<double> flat = {0, 0, 0, 1, 1, 1, 2, 2, 2};
  EXPECT_THROW(data::normalise_biwi_mesh(flat, {0, 1, 2}), ct::Error);
}

TEST(PrepareBiwiAudio, FlvRoundTripIsExactForPcm) {
  const std::string dir = ct::test::temp_dir("prepare_flv");
  const auto s = tone(3000, 1, 44100);
  data::write_audio_flv(dir + "/a.flv", s, 1, 44100);
  const data::DecodedAudio d = data::decode_audio(dir + "/a.flv", 44100);
  EXPECT_EQ(d.codec, "pcm_s16le");
  EXPECT_EQ(d.source_rate, 44100);
  EXPECT_EQ(d.samples, s);
  // Stereo 22.05 kHz: averaged to mono, resampled to 44.1 kHz (twice as many samples, same tone).
  const auto st = tone(2205, 2, 22050);
  data::write_audio_flv(dir + "/b.flv", st, 2, 22050);
  const data::DecodedAudio e = data::decode_audio(dir + "/b.flv", 44100);
  EXPECT_EQ(e.source_channels, 2);
  EXPECT_NEAR(double(e.samples.size()), 4410.0, 40.0);
  double err = 0;
  for (size_t i = 200; i + 200 < e.samples.size(); ++i) {
    const double want = 8000.0 * std::sin(2 * M_PI * 440.0 * double(i) / 44100) + 50;
    err = std::max(err, std::abs(e.samples[i] - want));
  }
  EXPECT_LT(err, 80.0);  // within 1% of full scale
  // A lossy FLV codec decodes too (ADPCM: close, not exact).
  data::write_audio_flv(dir + "/c.flv", s, 1, 44100, "adpcm_swf");
  const data::DecodedAudio c = data::decode_audio(dir + "/c.flv", 44100);
  EXPECT_EQ(c.codec, "adpcm_swf");
  ASSERT_GE(c.samples.size(), s.size());
  double err2 = 0, sig2 = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    err2 += (double(c.samples[i]) - s[i]) * (double(c.samples[i]) - s[i]);
    sig2 += double(s[i]) * s[i];
  }
  EXPECT_LT(std::sqrt(err2 / sig2), 0.05);  // SNR above 26 dB
  std::ofstream(dir + "/bad.flv") << "FLV garbage";
  EXPECT_THROW(data::decode_audio(dir + "/bad.flv"), ct::FormatError);
  EXPECT_THROW(data::decode_audio(dir + "/absent.flv"), ct::FormatError);
}

TEST(PrepareBiwi, EndToEnd) {
  const Raw raw = make_raw("prepare_biwi_e2e");
  const std::string out = ct::test::temp_dir("prepare_biwi_e2e_out");
  const PrepareReport r = data::prepare_biwi(raw.dir, out, quiet());
  EXPECT_EQ(r.errors(), 0) << issue_text(r);
  EXPECT_EQ(r.sequences, 3);
  EXPECT_EQ(r.written, 3);
  EXPECT_EQ(r.frames, 7);
  EXPECT_EQ(r.wavs, 2);
  EXPECT_EQ(r.subjects, (std::vector<std::string>{"F1", "M1"}));
  EXPECT_EQ(r.missing_audio, (std::vector<std::string>{"M1_e01"}));

  struct Seq { const char* name; int frames; int first; double scale; };
  for (const Seq& s : {Seq{"F1_e01", 3, 0, 1.0}, Seq{"F1_e02", 2, 0, 2.0}, Seq{"M1_e01", 2, 5, 1.0}}) {
    const io::Array a = io::read_npy(out + "/vertices_npy/" + s.name + ".npy");
    ASSERT_EQ(a.shape, (std::vector<int64_t>{s.frames, 18})) << s.name;
    ASSERT_EQ(a.dtype, io::DType::F32);
    for (int t = 0; t < s.frames; ++t) {
      const auto want = expected_normalised(frame_xyz(s.first + t, s.scale));
      for (size_t k = 0; k < 18; ++k) ASSERT_NEAR(a.ptr<float>()[size_t(t) * 18 + k], want[k], 1e-6) << s.name << " " << t;
    }
  }
  // templates.pkl: float64 (V,3), normalised.
  const auto templ = io::pickle::load_array_dict(out + "/templates.pkl");
  ASSERT_EQ(templ.size(), 2u);
  std::vector<float> base_f(kBase.begin(), kBase.end());
  const auto tw = expected_normalised(base_f);  // F1 and M1 (1.5x) normalise to the same shape
  for (const char* s : {"F1", "M1"}) {
    const io::Array& t = templ.at(s);
    EXPECT_EQ(t.dtype, io::DType::F64);
    ASSERT_EQ(t.shape, (std::vector<int64_t>{6, 3}));
    for (size_t k = 0; k < 18; ++k) EXPECT_NEAR(t.at(int64_t(k)), tw[k], 1e-6) << s;
  }
  // BIWI.ply carries the template faces.
  const io::Mesh ply = io::read_ply(out + "/BIWI.ply");
  EXPECT_EQ(ply.faces, kFaces);
  // Audio: the PCM FLV comes out sample-exact as scipy would write int16 at 44.1 kHz.
  io::Array s = io::Array::zeros(io::DType::I16, {int64_t(raw.audio1.size())});
  std::memcpy(s.mutable_bytes(), raw.audio1.data(), raw.audio1.size() * 2);
  EXPECT_EQ(io::read_file(out + "/wav/F1_e01.wav"), data::scipy_wav_bytes(s, 44100));
  const io::AudioInfo info = io::audio_info(out + "/wav/F1_e02.wav");
  EXPECT_EQ(info.sample_rate, 44100);
  EXPECT_EQ(info.channels, 1);
  EXPECT_NEAR(r.audio_seconds, 0.1 + double(info.frames) / 44100, 1e-9);

  // Resume: nothing rewritten.
  const PrepareReport again = data::prepare_biwi(raw.dir, out, quiet());
  EXPECT_EQ(again.written, 0);
  EXPECT_EQ(again.skipped_finished, 3);
  EXPECT_EQ(again.wavs, 2);
  EXPECT_NEAR(again.audio_seconds, r.audio_seconds, 1e-9);
}

TEST(PrepareBiwi, OutputsReadableByPython) {
  if (ct::test::run_command("/usr/bin/python3 -c 'import numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 with numpy absent";
  const Raw raw = make_raw("prepare_biwi_py");
  const std::string out = ct::test::temp_dir("prepare_biwi_py_out");
  PrepareOptions o = quiet();
  o.biwi_vertex_dtype = io::DType::F64;
  data::prepare_biwi(raw.dir, out, o);
  // numpy reimplementation of the released preprocessing on the raw .vl files vs our output.
  const std::string script =
      "import numpy as np, pickle, sys, glob\n"
      "raw, out = sys.argv[1], sys.argv[2]\n"
      "F = np.array([[int(t.split('/')[0]) - 1 for t in l.split()[1:]] for l in open(raw + '/rigid_scans/F1.obj') if l.startswith('f ')])\n"
      "def norm(v):\n"
      "  v = v.astype(np.float64) * np.array([1, -1, -1]); v = v - v.mean(0)\n"
      "  a = 0.5 * np.linalg.norm(np.cross(v[F[:,1]] - v[F[:,0]], v[F[:,2]] - v[F[:,0]]), axis=1).sum()\n"
      "  return v / np.sqrt(a)\n"
      "fr = []\n"
      "for p in sorted(glob.glob(raw + '/faces/F1/e01/*.vl')):\n"
      "  b = open(p, 'rb').read(); n = np.frombuffer(b[:4], '<u4')[0]\n"
      "  fr.append(norm(np.frombuffer(b[4:], '<f4').reshape(n, 3)).reshape(-1))\n"
      "got = np.load(out + '/vertices_npy/F1_e01.npy')\n"
      "assert got.shape == (3, 18) and got.dtype == np.float64, (got.shape, got.dtype)\n"
      "print('maxdiff', np.abs(got - np.array(fr)).max())\n"
      "assert np.abs(got - np.array(fr)).max() < 1e-9\n"
      "t = pickle.load(open(out + '/templates.pkl', 'rb'))\n"
      "assert sorted(t) == ['F1', 'M1'] and t['F1'].shape == (6, 3) and t['F1'].dtype == np.float64\n";
  std::ofstream(out + "/check.py") << script;
  std::string log;
  EXPECT_EQ(0, ct::test::run_command("/usr/bin/python3 " + out + "/check.py " + raw.dir + " " + out, &log)) << log;
}

TEST(PrepareBiwi, BadInputIsReportedPerFile) {
  const Raw raw = make_raw("prepare_biwi_bad");
  const std::string f = raw.dir + "/faces";
  // F1/e03: frame 2 missing; F1/e04: one frame with 5 vertices; F1/e05: bad header;
  // F1/e06.tgz: truncated archive; F2: no template.
  mkdir_p(f + "/F1/e03");
  mkdir_p(f + "/F1/e04");
  mkdir_p(f + "/F1/e05");
  mkdir_p(f + "/F2/e01");
  write_vl(f + "/F1/e03/frame_1.vl", frame_xyz(0));
  write_vl(f + "/F1/e03/frame_3.vl", frame_xyz(1));
  write_vl(f + "/F1/e04/frame_1.vl", frame_xyz(0));
  auto small = frame_xyz(1);
  small.resize(15);
  write_vl(f + "/F1/e04/frame_2.vl", small);
  auto bytes = data::vl_bytes(frame_xyz(0));
  bytes.resize(bytes.size() - 2);
  io::write_file_atomic(f + "/F1/e05/frame_1.vl", bytes.data(), bytes.size());
  const auto tgz = io::read_file(f + "/F1/e02.tgz");
  io::write_file_atomic(f + "/F1/e06.tgz", tgz.data(), tgz.size() / 2);
  write_vl(f + "/F2/e01/frame_1.vl", frame_xyz(0));
  const std::string out = ct::test::temp_dir("prepare_biwi_bad_out");
  const PrepareReport r = data::prepare_biwi(raw.dir, out, quiet());
  const std::string s = r.summary();
  EXPECT_EQ(r.errors(), 5) << s;
  EXPECT_EQ(r.sequences, 3) << s;  // the three good ones still prepared
  EXPECT_NE(s.find("[F1_e03]"), std::string::npos) << s;
  EXPECT_NE(s.find("1 missing (2)"), std::string::npos) << s;
  EXPECT_NE(s.find("F1/e04/frame_2.vl: inconsistent vertex count: frame has 5 vertices"), std::string::npos) << s;
  EXPECT_NE(s.find("F1/e05/frame_1.vl: vertex count header"), std::string::npos) << s;
  EXPECT_NE(s.find("e06.tgz: "), std::string::npos) << s;
  EXPECT_NE(s.find("F2.obj: missing template"), std::string::npos) << s;
  for (const char* n : {"F1_e03", "F1_e04", "F1_e05", "F1_e06", "F2_e01"})
    EXPECT_FALSE(exists(out + "/vertices_npy/" + std::string(n) + ".npy")) << n;
  PrepareOptions o = quiet();
  o.allow_gaps = true;
  const PrepareReport g = data::prepare_biwi(raw.dir, out, o);
  EXPECT_EQ(g.errors(), 4) << g.summary();
  EXPECT_TRUE(exists(out + "/vertices_npy/F1_e03.npy"));
  EXPECT_EQ(g.skipped_finished, 3);
  // Dataset-level: no faces/ folder.
  EXPECT_THROW(data::prepare_biwi(out, out, quiet()), ct::FormatError);
}

// Archives are read with libarchive's built-in gzip/bzip2/xz only, and each member's
// stated size is checked against the template before anything is inflated.
TEST(PrepareBiwi, ArchivesAreSizeCheckedAndLimitedToBuiltInFilters) {
  const Raw raw = make_raw("prepare_biwi_archives");
  const std::string f = raw.dir + "/faces", stage = raw.dir + "/stage/more";
  mkdir_p(stage);
  write_vl(stage + "/frame_1.vl", frame_xyz(0));
  write_vl(stage + "/frame_2.vl", frame_xyz(1), 8);
  auto big = frame_xyz(2);
  big.resize(big.size() + 3 * 1000, 0.5f);  // a member of 1006 vertices for a 6-vertex template
  write_vl(stage + "/frame_3.vl", big);
  const std::string tar = "cd '" + stage + "' && tar c";
  // e07: xz and e08: bzip2 (both fine); e09: a member of the wrong size; e10: zstd (not enabled).
  EXPECT_EQ(0, ct::test::run_command(tar + "Jf '" + f + "/F1/e07.tar.xz' frame_1.vl frame_2.vl"));
  EXPECT_EQ(0, ct::test::run_command(tar + "jf '" + f + "/F1/e08.tar.bz2' frame_1.vl frame_2.vl"));
  EXPECT_EQ(0, ct::test::run_command(tar + "zf '" + f + "/F1/e09.tgz' frame_1.vl frame_3.vl"));
  EXPECT_EQ(0, ct::test::run_command(tar + "f - frame_1.vl frame_2.vl | zstd -q -o '" + f + "/F1/e10.tgz'"));
  const std::string out = ct::test::temp_dir("prepare_biwi_archives_out");
  const PrepareReport r = data::prepare_biwi(raw.dir, out, quiet());
  const std::string s = r.summary();
  EXPECT_TRUE(exists(out + "/vertices_npy/F1_e07.npy")) << s;
  EXPECT_TRUE(exists(out + "/vertices_npy/F1_e08.npy")) << s;
  EXPECT_EQ(io::read_npy(out + "/vertices_npy/F1_e08.npy").shape, (std::vector<int64_t>{2, 18}));
  EXPECT_NE(s.find("e09.tgz:frame_3.vl: member of 12076 bytes is not a frame of the template's 6 vertices (76 or 80 bytes)"),
            std::string::npos) << s;
  EXPECT_NE(s.find("e10.tgz: "), std::string::npos) << s;
  EXPECT_FALSE(exists(out + "/vertices_npy/F1_e09.npy"));
  EXPECT_FALSE(exists(out + "/vertices_npy/F1_e10.npy"));
  EXPECT_EQ(r.errors(), 2) << s;
}
