#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>

#include "codetalker/eval/manifest.h"
#include "codetalker/eval/metrics.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/array.h"
#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

using namespace codetalker;
using namespace codetalker::eval;
namespace fs = std::filesystem;

namespace {

Motion make(int64_t T, int64_t V, float fill = 0.f) {
  Motion m;
  m.frames = T;
  m.vertices = V;
  m.data.assign(static_cast<size_t>(T * V * 3), fill);
  return m;
}
float& at(Motion& m, int64_t t, int64_t v, int k) { return m.data[static_cast<size_t>((t * m.vertices + v) * 3 + k)]; }

void save(const std::string& path, const Motion& m) {
  io::write_npy(path, io::Array::from_floats(m.data, {m.frames, m.vertices * 3}));
}

void write_text(const std::string& path, const std::string& s) { std::ofstream(path) << s; }

}  // namespace

// ---------------------------------------------------------------- regions

TEST(EvalRegion, ParsesCommaAndWhitespaceLists) {
  EXPECT_EQ(parse_region_text("2, 6, 21", "a"), (std::vector<int64_t>{2, 6, 21}));
  EXPECT_EQ(parse_region_text("649,1572,1573", "b"), (std::vector<int64_t>{649, 1572, 1573}));
  EXPECT_EQ(parse_region_text(" 1  2\n3\t4 \n", "c"), (std::vector<int64_t>{1, 2, 3, 4}));
  EXPECT_EQ(parse_region_text("1, 2, 3", "d", true), (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(parse_region_text("4, 5, 4", "dup.txt"), (std::vector<int64_t>{4, 5, 4}));  // kept, as numpy does
  for (const char* bad : {"", "  ", "1,,2", "1,2,", ",1", "1, x", "1.5", "-3"})
    EXPECT_THROW(parse_region_text(bad, "bad.txt"), FormatError) << "'" << bad << "'";
  EXPECT_THROW(parse_region_text("0, 1", "m.txt", true), FormatError);
  try {
    parse_region_text("4, 5; 6", "semi.txt");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("semi.txt: not an integer index at byte 3"), std::string::npos) << e.what();
  }
}

TEST(EvalRegion, ReadsTextNpyAndPickleKey) {
  std::string d = test::temp_dir("eval_region");
  write_text(d + "/r.txt", "3, 1, 2");
  EXPECT_EQ(read_region(d + "/r.txt"), (std::vector<int64_t>{3, 1, 2}));
  EXPECT_THROW(read_region(d + "/r.txt", false, 3), FormatError);  // 3 out of range for V=3
  io::write_npy(d + "/r.npy", io::Array::from_doubles({5, 7}, {2}, io::DType::I64));
  EXPECT_EQ(read_region(d + "/r.npy"), (std::vector<int64_t>{5, 7}));
  io::write_npy(d + "/f.npy", io::Array::from_doubles({5, 7}, {2}, io::DType::F32));
  EXPECT_THROW(read_region(d + "/f.npy"), FormatError);
  io::pickle::save_array_dict(d + "/m.pkl", {{"lips", io::Array::from_doubles({9, 8}, {2}, io::DType::I64)}});
  EXPECT_EQ(read_region(d + "/m.pkl:lips"), (std::vector<int64_t>{9, 8}));
  EXPECT_THROW(read_region(d + "/m.pkl:nose"), FormatError);
  EXPECT_THROW(read_region(d + "/m.pkl"), FormatError);
  EXPECT_THROW(read_region(d + "/absent.txt"), FormatError);
}

TEST(EvalRegion, SharedRegionFiles) {
  CT_REQUIRE_SHARED(biwi_lve, "data/Doubiiu+CodeTalker/BIWI/regions/lve.txt");
  CT_REQUIRE_SHARED(biwi_fdd, "data/Doubiiu+CodeTalker/BIWI/regions/fdd.txt");
  auto lve = read_region(biwi_lve, false, 23370);
  EXPECT_EQ(lve.size(), 4996u);
  EXPECT_EQ(lve.front(), 2);
  EXPECT_EQ(lve.back(), 23339);
  EXPECT_EQ(read_region(biwi_fdd, false, 23370).size(), 7784u);
  CT_REQUIRE_SHARED(fd_lve, "data/uuembodiedsocialai+FaceDiffuser/data/vocaset/regions/lve.txt");
  EXPECT_EQ(read_region(fd_lve, false, 5023).size(), 428u);
  CT_REQUIRE_SHARED(masks, "data/psyai-net+SelfTalk_release/vocaset/FLAME_masks.pkl");
  EXPECT_EQ(read_region(masks + ":lips", false, 5023).size(), 254u);
  CT_REQUIRE_SHARED(upper, "data/tbesnier+ScanTalk/data/vocaset/masks/upper_mask.npy");
  auto u = read_region(upper, false, 5023);
  EXPECT_EQ(u.size(), 2511u);
  EXPECT_EQ(u.front(), 16);
}

// ---------------------------------------------------------------- closed forms

TEST(EvalMetrics, LveIsMeanOfPerFrameLipMaxSquaredDistance) {
  Motion gt = make(4, 5), pred = make(4, 5);
  const std::vector<int64_t> lip = {1, 3};
  for (int t = 0; t < 4; ++t) {
    at(pred, t, 1, 0) = 0.1f * (t + 1);  // squared 0.01 (t+1)^2
    at(pred, t, 3, 1) = 0.05f;           // squared 0.005 (wins nowhere)
    at(pred, t, 3, 2) = 0.05f;
    at(pred, t, 0, 0) = 10.f;  // not a lip vertex
  }
  auto per = lip_max_sq_error(gt, pred, lip);
  ASSERT_EQ(per.size(), 4u);
  EXPECT_NEAR(per[0], 0.01, 1e-7);
  EXPECT_NEAR(per[3], 0.16, 1e-7);
  std::vector<float> tmpl(15, 0.f);
  SequenceMetrics s = evaluate_sequence(gt, pred, tmpl, lip, {0});
  EXPECT_NEAR(s.lve, (0.01 + 0.04 + 0.09 + 0.16) / 4, 1e-7);
  // MVE: per frame the mean over 5 vertices of the distances.
  double mve = 0;
  for (int t = 0; t < 4; ++t) mve += (10.0 + 0.1 * (t + 1) + std::sqrt(0.005)) / 5;
  EXPECT_NEAR(s.mve, mve / 4, 1e-6);
}

TEST(EvalMetrics, FddIsSignedDifferenceOfUpperFaceStd) {
  // Template at 1: motion = vertex - 1. Vertex 0 alternates motion 0/1 in x
  // (squared norm 0/1: population std 0.5); vertex 2 alternates 0/2 (0/4: std 2).
  Motion gt = make(6, 3, 1.f), pred = make(6, 3, 1.f);
  for (int t = 0; t < 6; ++t) {
    at(gt, t, 0, 0) = 1.f + (t % 2);
    at(gt, t, 2, 0) = 1.f + 2 * (t % 2);
    at(pred, t, 0, 1) = 4.f;  // constant motion 3: std 0
  }
  std::vector<float> tmpl(9, 1.f);
  const std::vector<int64_t> upper = {0, 2};
  EXPECT_NEAR(upper_face_dynamics(gt, tmpl, upper), 1.25, 1e-9);
  EXPECT_NEAR(upper_face_dynamics(pred, tmpl, upper), 0.0, 1e-9);
  SequenceMetrics s = evaluate_sequence(gt, pred, tmpl, {1}, upper);
  EXPECT_NEAR(s.fdd, 1.25, 1e-9);
  SequenceMetrics r = evaluate_sequence(pred, gt, tmpl, {1}, upper);
  EXPECT_NEAR(r.fdd, -1.25, 1e-9);  // signed, no absolute value
}

TEST(EvalMetrics, PredictionIsCutToGroundTruthAndOneFrameShortIsComparedOverItsFrames) {
  Motion gt = make(3, 2), pred = make(4, 2);
  at(pred, 3, 0, 0) = 100.f;  // beyond the cut
  at(pred, 1, 0, 0) = 3.f;
  at(pred, 1, 0, 1) = 4.f;
  std::vector<float> tmpl(6, 0.f);
  SequenceMetrics s = evaluate_sequence(gt, pred, tmpl, {0}, {0});
  EXPECT_EQ(s.frames, 3);
  EXPECT_EQ(s.pred_frames, 4);
  EXPECT_NEAR(s.lve, 25.0 / 3, 1e-6);
  EXPECT_NEAR(s.mve, 5.0 / 2 / 3, 1e-6);
  // One frame short (60 fps ground truth at stride 2 against the speech's frame count).
  SequenceMetrics r = evaluate_sequence(pred, gt, tmpl, {0}, {0}, "short.npy");
  EXPECT_EQ(r.frames, 3);
  EXPECT_EQ(r.gt_frames, 4);
  Motion other = make(3, 4);
  EXPECT_THROW(evaluate_sequence(gt, other, tmpl, {0}, {0}, "v.npy"), FormatError);
}

// One rule for every dataset (compared_frames): within one frame the shorter length, further
// apart an error naming the file and both lengths, unless asked for.
TEST(EvalMetrics, FrameCountsMoreThanOneFrameApartAreAnErrorUnlessAskedFor) {
  EXPECT_EQ(compared_frames(31, 30, false, "p.npy"), 30);
  EXPECT_EQ(compared_frames(30, 31, false, "p.npy"), 30);
  EXPECT_EQ(compared_frames(30, 30, false, "p.npy"), 30);
  try {
    compared_frames(61, 30, false, "recon.npy");  // 30 fps against 60 fps
    FAIL();
  } catch (const FormatError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("recon.npy"), std::string::npos) << m;
    EXPECT_NE(m.find("30 frames, the ground truth 61"), std::string::npos) << m;
    EXPECT_NE(m.find("--allow-length-mismatch"), std::string::npos) << m;
  }
  EXPECT_THROW(compared_frames(30, 32, false, "p.npy"), FormatError);
  EXPECT_EQ(compared_frames(61, 30, true, "p.npy"), 30);
  EXPECT_EQ(compared_frames(63, 60, false, "p.npy", 3), 60);  // stage I, quant_factor 2
  EXPECT_THROW(compared_frames(64, 60, false, "p.npy", 3), FormatError);
  Motion gt = make(5, 2), pred = make(3, 2);
  EXPECT_THROW(evaluate_sequence(gt, pred, std::vector<float>(6, 0.f), {0}, {0}, "short.npy"), FormatError);
  EXPECT_EQ(evaluate_sequence(gt, pred, std::vector<float>(6, 0.f), {0}, {0}, "short.npy", true).frames, 3);
}

TEST(EvalMetrics, FrameChangeAndMotionless) {
  Motion m = make(3, 2);
  at(m, 1, 0, 0) = 3.f;
  at(m, 1, 0, 1) = 4.f;  // frame 0 -> 1: vertex 0 moves 5, frame 1 -> 2: 5 back
  EXPECT_NEAR(mean_frame_change(m), (5.0 + 5.0) / (2 * 2), 1e-9);
  EXPECT_EQ(mean_frame_change(make(1, 2)), 0.0);
  EXPECT_TRUE(motionless(1e-8, 1e-3));
  EXPECT_FALSE(motionless(5e-4, 1e-3));
  EXPECT_FALSE(motionless(0, 0));  // a still ground truth: nothing to compare with
}

TEST(EvalMetrics, LoadMotionShapesStrideAndNaN) {
  std::string d = test::temp_dir("eval_load");
  std::vector<float> v(4 * 2 * 3);
  for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>(i);
  io::write_npy(d + "/a.npy", io::Array::from_floats(v, {4, 2, 3}));
  Motion m = load_motion(d + "/a.npy", 2, 2);
  EXPECT_EQ(m.frames, 2);
  EXPECT_EQ(m.vertices, 2);
  EXPECT_EQ(m.data[6], 12.f);  // frame 2 of the original
  EXPECT_THROW(load_motion(d + "/a.npy", 3), FormatError);
  v[13] = NAN;
  io::write_npy(d + "/nan.npy", io::Array::from_floats(v, {4, 6}));
  try {
    load_motion(d + "/nan.npy");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("nan.npy: NaN at frame 2, vertex 0"), std::string::npos) << e.what();
  }
  io::write_npy(d + "/i.npy", io::Array::from_doubles({1, 2, 3}, {1, 3}, io::DType::I32));
  EXPECT_THROW(load_motion(d + "/i.npy"), FormatError);
  io::write_npy(d + "/bad.npy", io::Array::from_floats({1, 2, 3, 4}, {2, 2}));
  EXPECT_THROW(load_motion(d + "/bad.npy"), FormatError);
}

TEST(EvalMetrics, NamingHelpers) {
  EXPECT_EQ(subject_of("F2_e37"), "F2");
  EXPECT_EQ(sentence_of("F2_e37"), 37);
  EXPECT_EQ(subject_of("FaceTalk_170809_00138_TA_sentence21"), "FaceTalk_170809_00138_TA");
  EXPECT_EQ(sentence_of("FaceTalk_170809_00138_TA_sentence21"), 21);
  int lo = 0, hi = 0;
  parse_sentence_range("37-40", lo, hi);
  EXPECT_EQ(lo, 37);
  EXPECT_EQ(hi, 40);
  EXPECT_THROW(parse_sentence_range("40-37", lo, hi), FormatError);
  EXPECT_THROW(parse_sentence_range("a", lo, hi), FormatError);
}

// ---------------------------------------------------------------- folder evaluation

namespace {

// A tiny BIWI-style dataset root: vertices_npy/, regions/, templates.pkl, pred/.
struct Fixture {
  std::string root, gt, pred;
  static constexpr int64_t V = 6;
  explicit Fixture(const std::string& name, const std::vector<std::string>& subjects = {"F2", "M3"},
                   const std::string& pred_folder = "pred") {
    root = test::temp_dir(name);
    gt = root + "/vertices_npy";
    pred = root + "/" + pred_folder;
    fs::create_directories(gt);
    fs::create_directories(pred);
    fs::create_directories(root + "/regions");
    write_text(root + "/regions/lve.txt", "1, 2");
    write_text(root + "/regions/fdd.txt", "0, 4");
    std::map<std::string, io::Array> templates;
    for (const auto& s : subjects) templates[s] = io::Array::from_doubles(std::vector<double>(V * 3, 0.0), {V, 3});
    io::pickle::save_array_dict(root + "/templates.pkl", templates);
  }
};

}  // namespace

TEST(EvalFolder, FrameWeightedLveSequenceMeanFddAndMissingFiles) {
  Fixture f("eval_folder");
  // F2_e37: 2 frames, lip error 1 per frame; F2_e38: 4 frames, lip error 4; M3_e37: 2 frames, lip error 0.
  struct S {
    const char* stem;
    int frames;
    float off;
  };
  for (S s : {S{"F2_e37", 2, 1.f}, S{"F2_e38", 4, 2.f}, S{"M3_e37", 2, 0.f}, S{"M3_e12", 3, 9.f}}) {
    Motion g = make(s.frames, Fixture::V), p = make(s.frames + 1, Fixture::V);
    for (int t = 0; t < s.frames; ++t) at(p, t, 1, 2) = s.off;
    save(f.gt + "/" + s.stem + ".npy", g);
    save(f.pred + "/" + std::string(s.stem) + "_condition_" + subject_of(s.stem) + ".npy", p);
  }
  EvalOptions o;
  o.gt_dir = f.gt;
  o.pred_dir = f.pred;
  o.sentence_min = 37;
  o.sentence_max = 40;
  o.dataset = Dataset::BIWI;  // 6 vertices say nothing about the frame rate
  EvalResult r = evaluate(o);
  ASSERT_EQ(r.sequences.size(), 3u);
  EXPECT_EQ(r.total.frames, 8);
  EXPECT_NEAR(r.total.lve, (2 * 1.0 + 4 * 4.0 + 2 * 0.0) / 8, 1e-9);  // frame-weighted, not per sequence
  EXPECT_NEAR(r.per_subject.at("F2").lve, (2 * 1.0 + 4 * 4.0) / 6, 1e-9);
  EXPECT_EQ(r.per_subject.at("M3").sequences, 1);
  EXPECT_NEAR(r.total.mve, (2 * 1.0 + 4 * 2.0) / 6 / 8, 1e-9);
  EXPECT_TRUE(r.lip_region.find("regions/lve.txt") != std::string::npos);
  std::string table = format_eval_table(r);
  EXPECT_NE(table.find("LVE x1e-4"), std::string::npos) << table;  // BIWI's unit
  std::string json = eval_result_json(r);
  EXPECT_NE(json.find("\"per_sequence\""), std::string::npos);

  // Missing predictions are listed, never silently dropped.
  fs::remove(f.pred + "/F2_e38_condition_F2.npy");
  fs::remove(f.pred + "/M3_e37_condition_M3.npy");
  try {
    evaluate(o);
    FAIL();
  } catch (const Error& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("2 of 3"), std::string::npos) << m;
    EXPECT_NE(m.find("F2_e38_condition_F2.npy"), std::string::npos) << m;
    EXPECT_NE(m.find("M3_e37_condition_M3.npy"), std::string::npos) << m;
  }
  o.allow_missing = true;
  EvalResult partial = evaluate(o);
  EXPECT_EQ(partial.sequences.size(), 1u);
  EXPECT_EQ(partial.missing.size(), 2u);
  // A requested subject without ground truth is an error.
  o.subjects = {"F2", "F9"};
  EXPECT_THROW(evaluate(o), FormatError);
}

TEST(EvalFolder, ConditionAllAndNamedAndMissingRegionDefaults) {
  Fixture f("eval_cond");
  Motion g = make(3, Fixture::V);
  save(f.gt + "/M3_e37.npy", g);
  Motion a = make(3, Fixture::V), b = make(3, Fixture::V);
  for (int t = 0; t < 3; ++t) at(b, t, 2, 0) = 2.f;
  save(f.pred + "/M3_e37_condition_F2.npy", a);
  save(f.pred + "/M3_e37_condition_M3.npy", b);
  EvalOptions o;
  o.gt_dir = f.gt;
  o.pred_dir = f.pred;
  o.condition = "all";
  o.dataset = Dataset::BIWI;
  EvalResult r = evaluate(o);
  ASSERT_EQ(r.sequences.size(), 2u);
  EXPECT_EQ(r.per_condition.size(), 2u);
  EXPECT_NEAR(r.per_condition.at("M3").lve, 4.0, 1e-9);
  EXPECT_NEAR(r.per_condition.at("F2").lve, 0.0, 1e-9);
  EXPECT_NEAR(r.total.lve, 2.0, 1e-9);
  o.condition = "F2";
  EXPECT_EQ(evaluate(o).sequences.size(), 1u);
  fs::remove(f.root + "/regions/fdd.txt");
  try {
    evaluate(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--upper-region"), std::string::npos) << e.what();
  }
}

// Independent re-computation with numpy, written the way the released
// cal_metric.py does it (list comprehensions over region vertices).
TEST(EvalFolder, AgreesWithNumpyRecomputation) {
  if (test::run_command("/usr/bin/python3 -c 'import numpy' >/dev/null") != 0)
    GTEST_SKIP() << "/usr/bin/python3 with numpy is missing";
  Fixture f("eval_numpy");
  std::mt19937 rng(3);
  std::normal_distribution<float> nd(0.f, 1e-3f);
  std::vector<double> tmpl(Fixture::V * 3);
  for (auto& x : tmpl) x = nd(rng);
  io::pickle::save_array_dict(f.root + "/templates.pkl", {{"F2", io::Array::from_doubles(tmpl, {Fixture::V, 3})},
                                                          {"M3", io::Array::from_doubles(tmpl, {Fixture::V, 3})}});
  write_text(f.root + "/regions/lve.txt", "0, 2, 3, 5");
  write_text(f.root + "/regions/fdd.txt", "1,4,5");
  int frames[] = {5, 9, 7};
  const char* stems[] = {"F2_e37", "F2_e40", "M3_e38"};
  for (int i = 0; i < 3; ++i) {
    Motion g = make(frames[i], Fixture::V), p = make(frames[i] + i % 2, Fixture::V);
    for (auto& x : g.data) x = nd(rng);
    for (auto& x : p.data) x = nd(rng);
    save(f.gt + "/" + stems[i] + ".npy", g);
    save(f.pred + "/" + std::string(stems[i]) + "_condition_" + subject_of(stems[i]) + ".npy", p);
  }
  EvalOptions o;
  o.gt_dir = f.gt;
  o.pred_dir = f.pred;
  o.templates = f.root + "/templates.pkl";
  o.dataset = Dataset::BIWI;
  EvalResult r = evaluate(o);
  write_text(f.root + "/ours.json", eval_result_json(r));
  const std::string py = R"PY(
import json, pickle, sys, numpy as np
root = sys.argv[1]
V = 6
tm = pickle.load(open(root + '/templates.pkl', 'rb'), encoding='latin1')
mouth_map = [int(i) for i in open(root + '/regions/lve.txt').read().split(', ')]
upper_map = [int(i) for i in open(root + '/regions/fdd.txt').read().split(',')]
gt_all, pred_all, diff = [], [], []
for stem in ['F2_e37', 'F2_e40', 'M3_e38']:
    subj = stem.split('_')[0]
    g = np.load(root + '/vertices_npy/' + stem + '.npy').reshape(-1, V, 3)
    p = np.load(root + '/pred/' + stem + '_condition_' + subj + '.npy').reshape(-1, V, 3)[:g.shape[0]]
    t = tm[subj].reshape(1, V, 3)
    gt_all.extend(list(g)); pred_all.extend(list(p))
    mg, mp = g - t, p - t
    sg = np.mean(np.std(np.sum(np.transpose(np.array([np.square(mg[:, v, :]) for v in upper_map]), (1, 0, 2)), axis=2), axis=0))
    sp = np.mean(np.std(np.sum(np.transpose(np.array([np.square(mp[:, v, :]) for v in upper_map]), (1, 0, 2)), axis=2), axis=0))
    diff.append(sg - sp)
G, P = np.array(gt_all), np.array(pred_all)
lve = np.mean(np.max(np.sum(np.transpose(np.array([np.square(G[:, v, :] - P[:, v, :]) for v in mouth_map]), (1, 0, 2)), axis=2), axis=1))
fdd = sum(diff) / len(diff)
mve = np.mean(np.linalg.norm(G - P, axis=2))
ours = json.load(open(root + '/ours.json'))
ok = all(abs(a - b) <= 1e-6 * abs(b) + 1e-15 for a, b in [(ours['lve'], lve), (ours['fdd'], fdd), (ours['mve'], mve)])
print(ours['lve'], lve, ours['fdd'], fdd, ours['mve'], mve, ours['frames'], G.shape[0])
sys.exit(0 if ok and ours['frames'] == G.shape[0] and ours['sequences'] == 3 else 1)
)PY";
  write_text(f.root + "/check.py", py);
  std::string out;
  EXPECT_EQ(test::run_command("/usr/bin/python3 " + f.root + "/check.py " + f.root, &out), 0) << out;
}

// ---------------------------------------------------------------- reconstruction

TEST(EvalRecon, L1MseAndL2AgainstDecimatedGroundTruth) {
  std::string d = test::temp_dir("eval_recon");
  fs::create_directories(d + "/gt");
  fs::create_directories(d + "/save/npy");
  const int64_t V = 4;
  Motion g = make(9, V);  // 60 fps: frames 0,2,4,6,8 are kept
  for (int t = 0; t < 9; ++t) at(g, t, 0, 0) = static_cast<float>(t);
  save(d + "/gt/FaceTalk_x_TA_sentence21.npy", g);
  Motion p = make(4, V);  // one frame short of the 5 decimated frames
  for (int t = 0; t < 4; ++t) {
    at(p, t, 0, 0) = static_cast<float>(2 * t);  // matches the decimated frame exactly
    for (int v = 1; v < V; ++v) {
      at(p, t, v, 0) = 0.3f;
      at(p, t, v, 1) = 0.4f;  // distance 0.5 on vertices 1..3
    }
  }
  save(d + "/save/npy/FaceTalk_x_TA_sentence21.npy", p);
  ReconOptions o;
  o.gt_dir = d + "/gt";
  o.pred_dir = d + "/save";
  o.dataset = Dataset::Vocaset;
  ReconResult r = evaluate_recon(o);
  ASSERT_EQ(r.sequences.size(), 1u);
  EXPECT_EQ(r.gt_stride, 2);
  EXPECT_EQ(r.sequences[0].gt_frames, 5);
  EXPECT_EQ(r.sequences[0].frames, 4);
  EXPECT_NEAR(r.l1, 3 * 0.7 / 12, 1e-7);
  EXPECT_NEAR(r.mse, 3 * 0.25 / 12, 1e-7);
  EXPECT_NEAR(r.l2, 3 * 0.5 / 4, 1e-7);
  EXPECT_NE(recon_result_json(r).find("\"mse\""), std::string::npos);
  // BIWI stride 1: 9 ground-truth frames against 4 reconstructed is not the same clip at the
  // same rate: an error naming the file, not a silently larger error (issue 31).
  o.dataset = Dataset::BIWI;
  try {
    evaluate_recon(o);
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("FaceTalk_x_TA_sentence21.npy: has 4 frames, the ground truth 9"),
              std::string::npos)
        << e.what();
  }
  o.allow_length_mismatch = true;  // asked for: cut to the shorter
  EXPECT_GT(evaluate_recon(o).l1, r.l1);
  o.allow_length_mismatch = false;
  o.dataset = Dataset::Vocaset;
  // Filtered by sentence: a GT without a reconstruction is listed.
  save(d + "/gt/FaceTalk_x_TA_sentence22.npy", g);
  o.sentence_min = 21;
  o.sentence_max = 40;
  try {
    evaluate_recon(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("sentence22.npy"), std::string::npos) << e.what();
  }
}

// ---------------------------------------------------------------- what `test` wrote

namespace {

// A VOCASET-layout root (60 fps files) with a test record as `codetalker test` writes it: a
// training subject A_TA (its own condition) and an unseen subject T_TA (one prediction per
// training subject), predictions one frame shorter than the ground truth at stride 2.
struct TestRun : Fixture {
  explicit TestRun(const std::string& name) : Fixture(name, {"A_TA", "B_TA", "T_TA"}, "run/result") {
    // 61 frames at 60 fps: 31 at stride 2; the speech gives 30.
    for (const char* stem : {"A_TA_sentence22", "T_TA_sentence21", "A_TA_sentence01", "B_TA_sentence02"}) {
      Motion g = make(61, V);
      for (int t = 0; t < 61; ++t) at(g, t, 1, 2) = 0.001f * static_cast<float>(t % 7);
      save(gt + "/" + stem + ".npy", g);
    }
    Motion p = make(30, V);
    for (int t = 0; t < 30; ++t) at(p, t, 1, 2) = 0.002f * static_cast<float>((2 * t) % 7);
    save(pred + "/A_TA_sentence22_condition_A_TA.npy", p);
    save(pred + "/T_TA_sentence21_condition_A_TA.npy", p);
    save(pred + "/T_TA_sentence21_condition_B_TA.npy", p);
    TestManifest m;
    m.stage = 2;
    m.dataset = Dataset::Vocaset;
    m.gt_stride = 2;
    m.gt_dir = gt;
    m.templates = root + "/templates.pkl";
    m.sequences = {{"A_TA_sentence22", {"A_TA"}}, {"T_TA_sentence21", {"A_TA", "B_TA"}}};
    write_test_manifest(pred, m);
  }
};

}  // namespace

TEST(EvalFolder, ScoresWhatTestWroteWithNoFlagsFromItsRecord) {
  TestRun run("eval_record");
  EvalOptions o;
  o.pred_dir = run.pred;  // nothing else: the record names the rest
  EvalResult r = evaluate(o);
  EXPECT_EQ(r.manifest, run.pred + "/test.json");
  EXPECT_EQ(r.dataset, Dataset::Vocaset);
  EXPECT_EQ(r.gt_stride, 2);
  ASSERT_EQ(r.sequences.size(), 3u);  // the seen subject once, the unseen one per training subject
  for (const auto& s : r.sequences) {
    EXPECT_EQ(s.gt_frames, 31) << s.pred_path;
    EXPECT_EQ(s.frames, 30) << s.pred_path;  // one frame short: compared over its frames
  }
  EXPECT_EQ(r.per_condition.size(), 2u);
  EXPECT_FALSE(r.total.motionless());
  // The same from a README-style call with --gt (and the rest defaulted).
  o.gt_dir = run.gt;
  EXPECT_EQ(evaluate(o).sequences.size(), 3u);
  // A --dataset that contradicts the record is an error, not another stride.
  o.dataset = Dataset::BIWI;
  EXPECT_THROW(evaluate(o), FormatError);
  o.dataset = Dataset::Auto;
  // A prediction the record lists and the folder lacks is reported by name.
  fs::remove(run.pred + "/T_TA_sentence21_condition_B_TA.npy");
  try {
    evaluate(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("T_TA_sentence21_condition_B_TA.npy"), std::string::npos) << e.what();
  }
}

TEST(EvalFolder, WithoutARecordTheStrideIsNeverGuessedAndAutoFindsTheConditions) {
  TestRun run("eval_norecord");
  fs::remove(run.pred + "/test.json");
  EvalOptions o;
  o.pred_dir = run.pred;
  o.gt_dir = run.gt;
  o.sentence_min = 21;
  o.sentence_max = 40;
  try {
    evaluate(o);  // 6 vertices: neither VOCASET nor BIWI, and no record
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("--dataset vocaset"), std::string::npos) << e.what();
  }
  o.dataset = Dataset::Vocaset;
  const EvalResult r = evaluate(o);  // auto: A's own condition, every condition of T
  EXPECT_EQ(r.sequences.size(), 3u);
  EXPECT_TRUE(r.manifest.empty());
}

TEST(EvalFolder, StillPredictionsAreFlaggedDegenerate) {
  TestRun run("eval_still");
  for (const char* f : {"A_TA_sentence22_condition_A_TA", "T_TA_sentence21_condition_A_TA",
                        "T_TA_sentence21_condition_B_TA"})
    save(run.pred + "/" + f + ".npy", make(30, TestRun::V, 0.01f));
  EvalOptions o;
  o.pred_dir = run.pred;
  const EvalResult r = evaluate(o);
  EXPECT_TRUE(r.total.motionless());
  EXPECT_EQ(r.total.pred_change, 0.0);
  EXPECT_GT(r.total.gt_change, 0.0);
  EXPECT_NE(format_eval_table(r).find("DEGENERATE"), std::string::npos) << format_eval_table(r);
  EXPECT_NE(eval_result_json(r).find("\"motionless\": true"), std::string::npos);
}

TEST(EvalManifest, RoundTripsAndRefusesNamesOutsideTheFolder) {
  const std::string d = test::temp_dir("eval_manifest");
  TestManifest m;
  m.stage = 1;
  m.dataset = Dataset::BIWI;
  m.gt_stride = 1;
  m.frame_window = 4;
  m.gt_dir = "/data/BIWI/vertices_npy";
  m.templates = "/data/BIWI/templates.pkl";
  m.sequences = {{"F2_e37", {}}};
  fs::create_directories(d + "/save/npy");
  write_test_manifest(d + "/save", m);
  std::string path;
  const auto back = find_test_manifest(d + "/save/npy", &path);  // a stage-I npy/ folder
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(path, d + "/save/test.json");
  EXPECT_EQ(back->stage, 1);
  EXPECT_EQ(back->dataset, Dataset::BIWI);
  EXPECT_EQ(back->frame_window, 4);
  EXPECT_EQ(back->gt_dir, m.gt_dir);
  ASSERT_EQ(back->sequences.size(), 1u);
  EXPECT_EQ(back->sequences[0].stem, "F2_e37");
  EXPECT_FALSE(find_test_manifest(d).has_value());
  m.sequences = {{"../../etc/passwd", {}}};
  write_test_manifest(d + "/save", m);
  EXPECT_THROW(find_test_manifest(d + "/save"), FormatError);
  write_text(d + "/save/test.json", "{\"format\": \"something else\"}");
  EXPECT_THROW(find_test_manifest(d + "/save"), FormatError);
}
