// VOCASET preparation: tiny raw sets built here (data_verts.npy + pickles),
// outputs checked byte for byte against numpy/scipy and by closed form.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <filesystem>
#include <map>

#include "codetalker/data/prepare.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

namespace ct = codetalker;
namespace io = codetalker::io;
namespace pk = codetalker::io::pickle;
using ct::data::PrepareIssue;
using ct::data::PrepareOptions;
using ct::data::PrepareReport;

namespace {

constexpr int64_t kV = 7;     // vertices per frame
constexpr int64_t kRows = 20; // rows in data_verts.npy

bool exists(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0;
}

std::vector<uint8_t> bytes_of(const std::string& p) { return io::read_file(p); }

float row_value(int64_t row, int64_t k) { return float(row) * 100.f + float(k) * 0.25f - 3.f; }

io::Array audio_i16(int n, int seed) {
  io::Array a = io::Array::zeros(io::DType::I16, {n});
  int16_t* p = reinterpret_cast<int16_t*>(a.mutable_bytes());
  for (int i = 0; i < n; ++i) p[i] = int16_t((i * 37 + seed * 1001) % 20000 - 10000);
  return a;
}

pk::ValuePtr audio_entry(const io::Array& a, int rate) {
  auto d = pk::Value::dict();
  d->set("audio", pk::Value::ndarray(a));
  d->set("sample_rate", pk::Value::integer(rate));
  return d;
}

pk::ValuePtr frames(const std::vector<std::pair<int64_t, int64_t>>& fr) {
  auto d = pk::Value::dict();
  for (const auto& [f, r] : fr) d->set(pk::Value::integer(f), pk::Value::integer(r));
  return d;
}

void save_pickle(const std::string& path, const pk::Value& v) {
  const std::string b = pk::dumps(v);
  io::write_file_atomic(path, b.data(), b.size());
}

// Raw set: subject A: s01 (frames 0..2 stored out of order -> rows 5,3,9),
// s02 (rows 10,11); subject B: s01 (rows 0,1,2,3); audio for A/s01 (int16),
// A/s02 (float32 stereo, 16 kHz), and B/s03 (no frames); B/s01 has no audio.
struct RawSet {
  std::string dir;
  io::Array a1, a2, a3;
};

RawSet make_raw(const std::string& name) {
  RawSet r;
  r.dir = ct::test::temp_dir(name);
  std::vector<float> v(size_t(kRows * kV * 3));
  for (int64_t row = 0; row < kRows; ++row)
    for (int64_t k = 0; k < kV * 3; ++k) v[size_t(row * kV * 3 + k)] = row_value(row, k);
  io::write_npy(r.dir + "/data_verts.npy", io::Array::from_floats(v, {kRows, kV, 3}));

  auto idx = pk::Value::dict();
  auto a = pk::Value::dict();
  a->set("s01", frames({{2, 9}, {0, 5}, {1, 3}}));
  a->set("s02", frames({{0, 10}, {1, 11}}));
  auto b = pk::Value::dict();
  b->set("s01", frames({{0, 0}, {1, 1}, {2, 2}, {3, 3}}));
  idx->set("A", a);
  idx->set("B", b);
  save_pickle(r.dir + "/subj_seq_to_idx.pkl", *idx);

  r.a1 = audio_i16(441, 1);
  std::vector<float> st(2 * 300);
  for (size_t i = 0; i < st.size(); ++i) st[i] = float(i % 17) / 17.f - 0.5f;
  r.a2 = io::Array::from_floats(st, {300, 2});
  r.a3 = audio_i16(100, 3);
  auto au = pk::Value::dict();
  auto aa = pk::Value::dict();
  aa->set("s01", audio_entry(r.a1, 22000));
  aa->set("s02", audio_entry(r.a2, 16000));
  auto ab = pk::Value::dict();
  ab->set("s03", audio_entry(r.a3, 22000));
  au->set("A", aa);
  au->set("B", ab);
  save_pickle(r.dir + "/raw_audio_fixed.pkl", *au);

  std::map<std::string, io::Array> templ;
  templ["A"] = io::Array::from_floats(std::vector<float>(size_t(kV * 3), 1.f), {kV, 3});
  templ["B"] = io::Array::from_floats(std::vector<float>(size_t(kV * 3), 2.f), {kV, 3});
  pk::save_array_dict(r.dir + "/templates.pkl", templ);
  return r;
}

PrepareOptions quiet() {
  PrepareOptions o;
  o.quiet = true;
  return o;
}

bool python_has(const std::string& modules) {
  return ct::test::run_command("/usr/bin/python3 -c 'import " + modules + "' >/dev/null 2>&1") == 0;
}

int count_errors(const PrepareReport& r) { return int(r.errors()); }

}  // namespace

TEST(PrepareWav, HeaderFieldsClosedForm) {
  const io::Array a = audio_i16(5, 0);
  const auto b = ct::data::scipy_wav_bytes(a, 22000);
  ASSERT_EQ(b.size(), 44u + 10u);
  auto u32 = [&](size_t at) { return uint32_t(b[at]) | uint32_t(b[at + 1]) << 8 | uint32_t(b[at + 2]) << 16 | uint32_t(b[at + 3]) << 24; };
  auto u16 = [&](size_t at) { return uint32_t(b[at]) | uint32_t(b[at + 1]) << 8; };
  EXPECT_EQ(0, std::memcmp(b.data(), "RIFF", 4));
  EXPECT_EQ(u32(4), 46u);
  EXPECT_EQ(0, std::memcmp(b.data() + 8, "WAVEfmt ", 8));
  EXPECT_EQ(u32(16), 16u);
  EXPECT_EQ(u16(20), 1u);      // PCM
  EXPECT_EQ(u16(22), 1u);      // mono
  EXPECT_EQ(u32(24), 22000u);
  EXPECT_EQ(u32(28), 44000u);  // byte rate
  EXPECT_EQ(u16(32), 2u);
  EXPECT_EQ(u16(34), 16u);
  EXPECT_EQ(0, std::memcmp(b.data() + 36, "data", 4));
  EXPECT_EQ(u32(40), 10u);
  EXPECT_EQ(0, std::memcmp(b.data() + 44, a.bytes(), 10));
  // Float: fmt of 18 bytes (cbSize) + fact chunk.
  const auto f = ct::data::scipy_wav_bytes(io::Array::from_floats({0.5f, -0.5f}, {2}), 8000);
  ASSERT_EQ(f.size(), 58u + 8u);
  EXPECT_EQ(f[20], 3);
  EXPECT_EQ(0, std::memcmp(f.data() + 38, "fact", 4));
  EXPECT_THROW(ct::data::scipy_wav_bytes(io::Array::zeros(io::DType::U16, {3}), 8000), ct::Error);
  EXPECT_THROW(ct::data::scipy_wav_bytes(a, 0), ct::Error);
}

TEST(PrepareWav, BytesMatchScipy) {
  if (!python_has("numpy, scipy.io.wavfile")) GTEST_SKIP() << "/usr/bin/python3 with numpy+scipy absent";
  const std::string dir = ct::test::temp_dir("prepare_wav_scipy");
  struct Case { const char* name; io::Array a; int rate; };
  std::vector<float> st(2 * 9);
  for (size_t i = 0; i < st.size(); ++i) st[i] = float(i) * 0.1f - 0.7f;
  const std::vector<Case> cases = {
      {"i16", audio_i16(101, 2), 22000},
      {"f32_stereo", io::Array::from_floats(st, {9, 2}), 16000},
      {"f64", io::Array::from_floats(st, {18}).astype(io::DType::F64), 44100},
      {"u8", audio_i16(7, 1).astype(io::DType::U8), 8000},
      {"i32", audio_i16(33, 4).astype(io::DType::I32), 48000},
  };
  for (const auto& c : cases) {
    const std::string in = dir + "/" + c.name + ".npy", out = dir + "/" + c.name + ".wav";
    io::write_npy(in, c.a);
    std::string log;
    ASSERT_EQ(0, ct::test::run_command("/usr/bin/python3 -c \"import numpy as np, scipy.io.wavfile as w, sys; "
                                       "w.write(sys.argv[2], " + std::to_string(c.rate) + ", np.load(sys.argv[1]))\" " +
                                       in + " " + out, &log)) << log;
    EXPECT_EQ(bytes_of(out), ct::data::scipy_wav_bytes(c.a, c.rate)) << c.name;
  }
}

TEST(PrepareVocaset, WritesSequencesInFrameOrder) {
  const RawSet raw = make_raw("prepare_voca_basic");
  const std::string out = ct::test::temp_dir("prepare_voca_basic_out");
  const PrepareReport r = ct::data::prepare_vocaset(raw.dir, out, quiet());
  EXPECT_EQ(count_errors(r), 0) << r.summary();
  EXPECT_EQ(r.sequences, 3);
  EXPECT_EQ(r.written, 3);
  EXPECT_EQ(r.frames, 3 + 2 + 4);
  EXPECT_EQ(r.wavs, 3);
  EXPECT_NEAR(r.audio_seconds, 441.0 / 22000 + 300.0 / 16000 + 100.0 / 22000, 1e-12);
  EXPECT_EQ(r.subjects, (std::vector<std::string>{"A", "B"}));
  EXPECT_EQ(r.missing_audio, (std::vector<std::string>{"B_s01"}));
  EXPECT_EQ(r.missing_frames, (std::vector<std::string>{"B_s03"}));
  EXPECT_NE(r.summary().find("missing audio (1): B_s01"), std::string::npos) << r.summary();

  // A_s01: frames 0,1,2 -> rows 5,3,9, shape (3, 21), float32, bytes = np.save's.
  const io::Array a = io::read_npy(out + "/vertices_npy/A_s01.npy");
  ASSERT_EQ(a.shape, (std::vector<int64_t>{3, kV * 3}));
  ASSERT_EQ(a.dtype, io::DType::F32);
  const int64_t rows[3] = {5, 3, 9};
  for (int t = 0; t < 3; ++t)
    for (int64_t k = 0; k < kV * 3; ++k) ASSERT_EQ(a.ptr<float>()[t * kV * 3 + k], row_value(rows[t], k));
  std::vector<float> expect;
  for (int64_t row : rows)
    for (int64_t k = 0; k < kV * 3; ++k) expect.push_back(row_value(row, k));
  EXPECT_EQ(bytes_of(out + "/vertices_npy/A_s01.npy"), io::npy_bytes(io::Array::from_floats(expect, {3, kV * 3})));

  EXPECT_EQ(bytes_of(out + "/wav/A_s01.wav"), ct::data::scipy_wav_bytes(raw.a1, 22000));
  EXPECT_EQ(bytes_of(out + "/wav/A_s02.wav"), ct::data::scipy_wav_bytes(raw.a2, 16000));
  EXPECT_EQ(bytes_of(out + "/wav/B_s03.wav"), ct::data::scipy_wav_bytes(raw.a3, 22000));
  EXPECT_FALSE(exists(out + "/vertices_npy/B_s03.npy"));
  EXPECT_FALSE(exists(out + "/wav/B_s01.wav"));
  // templates.pkl copied byte for byte.
  EXPECT_EQ(bytes_of(out + "/templates.pkl"), bytes_of(raw.dir + "/templates.pkl"));
}

TEST(PrepareVocaset, MatchesReleasedScriptInPython) {
  if (!python_has("numpy, scipy.io.wavfile, pickle")) GTEST_SKIP() << "/usr/bin/python3 with numpy+scipy absent";
  const RawSet raw = make_raw("prepare_voca_py");
  const std::string out = ct::test::temp_dir("prepare_voca_py_out");
  const std::string ref = ct::test::temp_dir("prepare_voca_py_ref");
  ct::data::prepare_vocaset(raw.dir, out, quiet());
  // process_voca_data.py, frames sorted (the released preprocessing: the rows in frame order).
  const std::string script =
      "import numpy as np, pickle, os, sys\n"
      "from scipy.io import wavfile\n"
      "src, dst = sys.argv[1], sys.argv[2]\n"
      "verts = np.load(os.path.join(src, 'data_verts.npy'), mmap_mode='r')\n"
      "audio = pickle.load(open(os.path.join(src, 'raw_audio_fixed.pkl'), 'rb'), encoding='latin1')\n"
      "idx = pickle.load(open(os.path.join(src, 'subj_seq_to_idx.pkl'), 'rb'), encoding='latin1')\n"
      "for sub in idx:\n"
      "  for seq in idx[sub]:\n"
      "    rows = [verts[idx[sub][seq][f]] for f in sorted(idx[sub][seq])]\n"
      "    np.save(os.path.join(dst, sub + '_' + seq + '.npy'), np.array(rows).reshape(-1, verts.shape[1] * 3))\n"
      "for sub in audio:\n"
      "  for seq in audio[sub]:\n"
      "    wavfile.write(os.path.join(dst, sub + '_' + seq + '.wav'), audio[sub][seq]['sample_rate'], audio[sub][seq]['audio'])\n";
  std::ofstream(ref + "/process.py") << script;
  std::string log;
  ASSERT_EQ(0, ct::test::run_command("/usr/bin/python3 " + ref + "/process.py " + raw.dir + " " + ref, &log)) << log;
  for (const char* n : {"A_s01", "A_s02", "B_s01"})
    EXPECT_EQ(bytes_of(out + "/vertices_npy/" + n + ".npy"), bytes_of(ref + "/" + n + ".npy")) << n;
  for (const char* n : {"A_s01", "A_s02", "B_s03"})
    EXPECT_EQ(bytes_of(out + "/wav/" + n + ".wav"), bytes_of(ref + "/" + n + ".wav")) << n;
}

TEST(PrepareVocaset, ResumesAndSkipsFinishedSequences) {
  const RawSet raw = make_raw("prepare_voca_resume");
  const std::string out = ct::test::temp_dir("prepare_voca_resume_out");
  ct::data::prepare_vocaset(raw.dir, out, quiet());
  // An interrupted run: one output missing, one truncated, one stale temporary.
  std::remove((out + "/vertices_npy/A_s02.npy").c_str());
  const auto full = bytes_of(out + "/vertices_npy/B_s01.npy");
  io::write_file_atomic(out + "/vertices_npy/B_s01.npy", full.data(), 100);
  std::ofstream(out + "/vertices_npy/A_s02.npy.tmp.a1B2c3") << "partial";
  std::ofstream(out + "/vertices_npy/notes.tmp.txt") << "a user's file";  // not our pattern: kept
  std::ofstream(out + "/wav/A_s01.wav", std::ios::app) << "x";  // wrong size -> rewritten
  const PrepareReport r = ct::data::prepare_vocaset(raw.dir, out, quiet());
  EXPECT_EQ(count_errors(r), 0) << r.summary();
  EXPECT_EQ(r.written, 2);
  EXPECT_EQ(r.skipped_finished, 1);
  EXPECT_EQ(bytes_of(out + "/vertices_npy/B_s01.npy"), full);
  EXPECT_FALSE(exists(out + "/vertices_npy/A_s02.npy.tmp.a1B2c3"));
  EXPECT_TRUE(exists(out + "/vertices_npy/notes.tmp.txt"));
  EXPECT_EQ(bytes_of(out + "/wav/A_s01.wav"), ct::data::scipy_wav_bytes(raw.a1, 22000));
  const PrepareReport again = ct::data::prepare_vocaset(raw.dir, out, quiet());
  EXPECT_EQ(again.written, 0);
  EXPECT_EQ(again.skipped_finished, 3);
  PrepareOptions force = quiet();
  force.force = true;
  EXPECT_EQ(ct::data::prepare_vocaset(raw.dir, out, force).written, 3);
}

TEST(PrepareVocaset, BadSequencesAreReportedAndNotWritten) {
  RawSet raw = make_raw("prepare_voca_bad");
  auto idx = pk::Value::dict();
  auto a = pk::Value::dict();
  a->set("s01", frames({{0, 1}, {1, 2}}));
  a->set("s02", frames({{0, 1}, {1, kRows}}));        // row out of range
  a->set("s03", frames({{0, 1}, {1, 2}, {4, 3}}));     // frames 2-3 missing
  a->set("s04", pk::Value::list());                     // not a dict
  idx->set("A", a);
  save_pickle(raw.dir + "/subj_seq_to_idx.pkl", *idx);
  const std::string out = ct::test::temp_dir("prepare_voca_bad_out");
  const PrepareReport r = ct::data::prepare_vocaset(raw.dir, out, quiet());
  EXPECT_EQ(r.sequences, 1);
  EXPECT_EQ(count_errors(r), 3) << r.summary();
  const std::string s = r.summary();
  EXPECT_NE(s.find("[A_s02]"), std::string::npos) << s;
  EXPECT_NE(s.find("outside data_verts.npy"), std::string::npos) << s;
  EXPECT_NE(s.find("[A_s03]"), std::string::npos) << s;
  EXPECT_NE(s.find("2 missing (2-3)"), std::string::npos) << s;
  EXPECT_NE(s.find("subj_seq_to_idx.pkl"), std::string::npos) << s;
  EXPECT_TRUE(exists(out + "/vertices_npy/A_s01.npy"));
  for (const char* n : {"A_s02", "A_s03", "A_s04"}) EXPECT_FALSE(exists(out + "/vertices_npy/" + n + ".npy")) << n;
  PrepareOptions gaps = quiet();
  gaps.allow_gaps = true;
  const PrepareReport g = ct::data::prepare_vocaset(raw.dir, out, gaps);
  EXPECT_EQ(count_errors(g), 2);
  ASSERT_TRUE(exists(out + "/vertices_npy/A_s03.npy"));
  EXPECT_EQ(io::read_npy(out + "/vertices_npy/A_s03.npy").shape, (std::vector<int64_t>{3, kV * 3}));
}

TEST(PrepareVocaset, DatasetLevelProblemsThrowNamingTheFile) {
  RawSet raw = make_raw("prepare_voca_fatal");
  const std::string out = ct::test::temp_dir("prepare_voca_fatal_out");
  std::remove((raw.dir + "/raw_audio_fixed.pkl").c_str());
  try {
    ct::data::prepare_vocaset(raw.dir, out, quiet());
    FAIL() << "expected FormatError";
  } catch (const ct::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("raw_audio_fixed.pkl: missing"), std::string::npos) << e.what();
  }
  raw = make_raw("prepare_voca_fatal2");
  io::write_npy(raw.dir + "/data_verts.npy", io::Array::from_floats(std::vector<float>(12, 0.f), {2, 6}));
  EXPECT_THROW(ct::data::prepare_vocaset(raw.dir, out, quiet()), ct::FormatError);
  raw = make_raw("prepare_voca_fatal3");
  std::ofstream(raw.dir + "/subj_seq_to_idx.pkl", std::ios::trunc) << "not a pickle";
  EXPECT_THROW(ct::data::prepare_vocaset(raw.dir, out, quiet()), ct::FormatError);
}

TEST(PrepareVocaset, NormalisedTemplatesAreProtocol2Arrays) {
  RawSet raw = make_raw("prepare_voca_templ");
  std::map<std::string, io::Array> flat;
  flat["A"] = io::Array::from_floats(std::vector<float>(size_t(kV * 3), 0.5f), {kV * 3});
  pk::save_array_dict(raw.dir + "/templates.pkl", flat);
  const std::string out = ct::test::temp_dir("prepare_voca_templ_out");
  PrepareOptions o = quiet();
  o.normalise_templates = true;
  const PrepareReport r = ct::data::prepare_vocaset(raw.dir, out, o);
  const auto t = pk::load_array_dict(out + "/templates.pkl");
  ASSERT_EQ(t.count("A"), 1u);
  EXPECT_EQ(t.at("A").shape, (std::vector<int64_t>{kV, 3}));
  EXPECT_EQ(t.at("A").at(5), 0.5);
  EXPECT_NE(r.summary().find("no template for subject B"), std::string::npos) << r.summary();
}

// Hostile but well-formed raw files: names that would steer output paths, negative rows.
TEST(PrepareVocaset, HostileNamesAndRowsAreRefusedNotFollowed) {
  RawSet raw = make_raw("prepare_voca_hostile");
  auto idx = pk::Value::dict();
  auto a = pk::Value::dict();
  a->set("s01", frames({{0, 1}, {1, 2}}));
  a->set("s05", frames({{0, -3}, {1, 2}, {2, -1}}));  // negative rows (read before the mapping)
  a->set("../../escape", frames({{0, 1}}));
  a->set(".hidden", frames({{0, 1}}));
  idx->set("A", a);
  auto evil = pk::Value::dict();
  evil->set("s01", frames({{0, 1}}));
  idx->set("../outside", evil);
  save_pickle(raw.dir + "/subj_seq_to_idx.pkl", *idx);
  const std::string parent = ct::test::temp_dir("prepare_voca_hostile_parent");
  const std::string out = parent + "/out";
  const PrepareReport r = ct::data::prepare_vocaset(raw.dir, out, quiet());
  const std::string s = r.summary();
  EXPECT_EQ(r.sequences, 1) << s;  // A_s01 only
  EXPECT_NE(s.find("2 row indices outside data_verts.npy's 0.." + std::to_string(kRows - 1)), std::string::npos) << s;
  EXPECT_NE(s.find("frame 0 -> row -3, frame 2 -> row -1"), std::string::npos) << s;
  EXPECT_NE(s.find("'../../escape' starts with a dot"), std::string::npos) << s;
  EXPECT_NE(s.find("'.hidden' starts with a dot"), std::string::npos) << s;
  EXPECT_NE(s.find("'../outside' starts with a dot"), std::string::npos) << s;
  // Nothing was written outside --out, and nothing under the refused names.
  int outside = 0;
  for (const auto& e : std::filesystem::recursive_directory_iterator(parent))
    if (e.path().string().rfind(out, 0) != 0) ++outside;
  EXPECT_EQ(outside, 0);
  EXPECT_FALSE(exists(out + "/vertices_npy/A_s05.npy"));
  EXPECT_TRUE(exists(out + "/vertices_npy/A_s01.npy"));
}
