// The synthetic dataset: face rig, visemes, eSpeak speech, the written layout
// (through the dataset loader and Python's pickle), audio/motion alignment,
// determinism, bad input and the committed configs.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <set>
#include <sstream>

#include "codetalker/data/dataset.h"
#include "codetalker/data/synth.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/config.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

namespace fs = std::filesystem;
namespace synth = codetalker::data::synth;
using namespace codetalker;

namespace {

std::string slurp(const std::string& path) {
  const auto b = io::read_file(path);
  return std::string(b.begin(), b.end());
}

double pearson(const std::vector<double>& a, const std::vector<double>& b) {
  const double n = static_cast<double>(a.size());
  const double ma = std::accumulate(a.begin(), a.end(), 0.0) / n, mb = std::accumulate(b.begin(), b.end(), 0.0) / n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

std::array<float, synth::kNumChannels> only(int channel, float w) {
  std::array<float, synth::kNumChannels> a{};
  a[channel] = w;
  return a;
}

}  // namespace

TEST(SynthFace, TopologyRegionsAndClosedLips) {
  const synth::Face f = synth::make_face({});
  const int64_t V = f.mesh.num_vertices();
  EXPECT_GE(V, 3000);  // a whole head at about VOCASET's density on the face
  EXPECT_LE(V, 5000);
  for (int32_t i : f.mesh.faces) ASSERT_TRUE(i >= 0 && i < V);
  ASSERT_EQ(f.fields.size(), static_cast<size_t>(synth::kNumChannels));
  for (const auto& fld : f.fields) ASSERT_EQ(fld.size(), f.mesh.vertices.size());

  // Regions: non-empty, in range, disjoint; the mouth seam is inside the lips.
  ASSERT_GT(f.lips.size(), 50u);
  ASSERT_GT(f.upper_face.size(), 100u);
  std::set<int64_t> lips(f.lips.begin(), f.lips.end());
  for (int64_t i : f.upper_face) EXPECT_FALSE(lips.count(i)) << i;
  for (int64_t i : f.lips) EXPECT_LT(i, V);
  ASSERT_GT(f.mouth_seam.size(), 8u);
  ASSERT_GE(f.upper_lip_mid, 0);
  for (const auto& [a, b] : f.mouth_seam) {
    EXPECT_TRUE(lips.count(a) && lips.count(b));
    for (int k = 0; k < 3; ++k) EXPECT_EQ(f.mesh.vertices[3 * a + k], f.mesh.vertices[3 * b + k]);  // closed
  }
  // Every triangle has area. The skin is one connected sheet (the eyeballs and the mouth
  // cavity are separate pieces) closed everywhere but at the neck: every skin vertex has at
  // least three neighbours, and its triangles face outwards, away from the head's centre.
  const auto nb = io::vertex_neighbours(f.mesh.faces, V);
  std::vector<char> skin_v(static_cast<size_t>(V), 0);
  std::vector<int64_t> stack{0};
  skin_v[0] = 1;
  while (!stack.empty()) {
    const int64_t i = stack.back();
    stack.pop_back();
    for (int32_t j : nb[static_cast<size_t>(i)])
      if (!skin_v[static_cast<size_t>(j)]) skin_v[static_cast<size_t>(j)] = 1, stack.push_back(j);
  }
  int64_t skin_count = 0;
  for (int64_t i = 0; i < V; ++i)
    if (skin_v[static_cast<size_t>(i)]) {
      ++skin_count;
      ASSERT_GE(nb[static_cast<size_t>(i)].size(), 3u) << i;
    }
  EXPECT_GT(skin_count, V * 85 / 100);
  EXPECT_LT(skin_count, V);  // eyeballs and cavity are not part of it
  for (const int64_t i : f.lips) EXPECT_TRUE(skin_v[static_cast<size_t>(i)]) << i;
  int64_t outward = 0, skin = 0;
  const auto& v = f.mesh.vertices;
  for (int64_t t = 0; t < f.mesh.num_faces(); ++t) {
    const int32_t* q = &f.mesh.faces[3 * t];
    float e1[3], e2[3];
    for (int k = 0; k < 3; ++k) e1[k] = v[3 * q[1] + k] - v[3 * q[0] + k], e2[k] = v[3 * q[2] + k] - v[3 * q[0] + k];
    const double nx = e1[1] * e2[2] - e1[2] * e2[1], ny = e1[2] * e2[0] - e1[0] * e2[2], nz = e1[0] * e2[1] - e1[1] * e2[0];
    ASSERT_GT(std::sqrt(nx * nx + ny * ny + nz * nz), 1e-10) << "degenerate triangle " << t;
    if (!skin_v[static_cast<size_t>(q[0])]) continue;
    double c[3];
    for (int k = 0; k < 3; ++k) c[k] = (v[3 * q[0] + k] + v[3 * q[1] + k] + v[3 * q[2] + k]) / 3.0;
    ++skin;
    outward += nx * c[0] + ny * c[1] + nz * (c[2] + 0.01) > 0;
  }
  EXPECT_GT(outward, skin * 98 / 100);

  // Jaw weight 1 opens the mouth by about two centimetres at the centre; the upper lip stays.
  std::vector<float> out(v.size());
  synth::deform(f, only(synth::kJaw, 1.0f), out.data());
  const double lower_dy = out[3 * f.lower_lip_mid + 1] - v[3 * f.lower_lip_mid + 1];
  const double upper_dy = out[3 * f.upper_lip_mid + 1] - v[3 * f.upper_lip_mid + 1];
  EXPECT_LT(lower_dy, -0.012);
  EXPECT_GT(lower_dy, -0.03);
  EXPECT_NEAR(upper_dy, 0.0, 1e-7);
  // Deformation is linear in the weight.
  std::vector<float> half(v.size());
  synth::deform(f, only(synth::kJaw, 0.5f), half.data());
  EXPECT_NEAR(half[3 * f.lower_lip_mid + 1] - v[3 * f.lower_lip_mid + 1], 0.5 * lower_dy, 1e-6);
  // Rounding narrows the mouth; spreading widens it; blinks move only the upper face.
  const auto corner = f.mouth_seam.back().first;  // rightmost seam pair (x > 0)
  synth::deform(f, only(synth::kRound, 1.0f), out.data());
  EXPECT_LT(out[3 * corner], v[3 * corner]);
  synth::deform(f, only(synth::kSpread, 1.0f), out.data());
  EXPECT_GT(out[3 * corner], v[3 * corner]);
  // The upper and lower lips move on their own.
  synth::deform(f, only(synth::kUpperLip, 1.0f), out.data());
  EXPECT_GT(out[3 * f.upper_lip_mid + 1] - v[3 * f.upper_lip_mid + 1], 0.001);
  EXPECT_NEAR(out[3 * f.lower_lip_mid + 1], v[3 * f.lower_lip_mid + 1], 1e-7);
  synth::deform(f, only(synth::kLowerLip, 1.0f), out.data());
  EXPECT_LT(out[3 * f.lower_lip_mid + 2] - v[3 * f.lower_lip_mid + 2], -0.001);
  EXPECT_NEAR(out[3 * f.upper_lip_mid + 2], v[3 * f.upper_lip_mid + 2], 1e-7);
  synth::deform(f, only(synth::kBlink, 1.0f), out.data());
  double lip_move = 0, upper_move = 0;
  for (int64_t i : f.lips) lip_move = std::max(lip_move, std::abs(double(out[3 * i + 1]) - v[3 * i + 1]));
  for (int64_t i : f.upper_face) upper_move = std::max(upper_move, std::abs(double(out[3 * i + 1]) - v[3 * i + 1]));
  EXPECT_LT(lip_move, 1e-6);
  EXPECT_GT(upper_move, 0.004);
}

// Every motion field has compact support: the skull, the back of the head, the neck below the
// jaw and the eyeballs do not move at all (exactly 0, so stage I can keep them exactly still;
// models/README.md), while the lips do.
TEST(SynthFace, MotionFieldsAreExactlyZeroOutsideTheirSupport) {
  const synth::Face f = synth::make_face({});
  const size_t V = f.mesh.vertices.size() / 3;
  size_t still = 0, still_high = 0, high = 0;
  for (size_t v = 0; v < V; ++v) {
    bool moves = false;
    for (const auto& field : f.fields)
      for (int k = 0; k < 3; ++k) moves = moves || field[3 * v + k] != 0.0f;
    const bool top = f.mesh.vertices[3 * v + 1] > 0.11f;  // above the forehead's brow field
    high += top;
    still += !moves;
    still_high += top && !moves;
  }
  EXPECT_GT(high, 100u);
  EXPECT_EQ(still_high, high);
  EXPECT_GT(still, 1600u) << "of " << V;  // 1,684 of 4,036 (gaussian tails gave 1,098)
  for (int64_t v : f.lips) {
    double n = 0;
    for (int k = 0; k < 3; ++k) n += std::abs(f.fields[synth::kJaw][3 * v + k]) + std::abs(f.fields[synth::kRound][3 * v + k]);
    EXPECT_GT(n, 0.0) << "lip vertex " << v;
  }
}

TEST(SynthFace, SubjectsShareTopologyButDifferInShape) {
  const auto a = synth::make_face(synth::subject_shape(1, 0)), b = synth::make_face(synth::subject_shape(1, 1));
  ASSERT_EQ(a.mesh.vertices.size(), b.mesh.vertices.size());
  EXPECT_EQ(a.mesh.faces, b.mesh.faces);
  EXPECT_EQ(a.lips, b.lips);
  double d = 0;
  for (size_t i = 0; i < a.mesh.vertices.size(); ++i) d = std::max(d, double(std::abs(a.mesh.vertices[i] - b.mesh.vertices[i])));
  EXPECT_GT(d, 0.002);
  // Deterministic for the seed; another seed gives another shape.
  EXPECT_EQ(synth::make_face(synth::subject_shape(1, 0)).mesh.vertices, a.mesh.vertices);
  EXPECT_NE(synth::make_face(synth::subject_shape(2, 0)).mesh.vertices, a.mesh.vertices);
  EXPECT_THROW(synth::make_face(synth::FaceShape{0.0}), Error);
}

TEST(SynthMotion, VisemeTable) {
  for (const char* p : {"p", "b", "m"}) EXPECT_EQ(synth::viseme_of(p).close, 1.0f) << p;
  EXPECT_GT(synth::viseme_of("a").jaw, synth::viseme_of("@").jaw);
  EXPECT_GT(synth::viseme_of("@").jaw, synth::viseme_of("i:").jaw);
  EXPECT_GT(synth::viseme_of("u:").round, 0.8f);
  EXPECT_EQ(synth::viseme_of("i:").round, 0.0f);
  EXPECT_GT(synth::viseme_of("i:").spread, synth::viseme_of("a").spread);
  EXPECT_GT(synth::viseme_of("oU").round, 0.3f);
  EXPECT_GT(synth::viseme_of("aU").round, 0.3f);
  const auto rest = synth::viseme_of("_:");
  EXPECT_EQ(rest.jaw + rest.round + rest.spread + rest.close, 0.0f);
  EXPECT_TRUE(synth::is_vowel("aI"));
  EXPECT_TRUE(synth::is_vowel("'a"));  // stress marks are ignored
  EXPECT_FALSE(synth::is_vowel("k"));
  EXPECT_FALSE(synth::is_vowel("_"));
}

TEST(SynthMotion, CurvesFollowPhonemesClosedForm) {
  // Silence, a 0.5 s "a", a 0.1 s "p", another "a", silence.
  const std::vector<synth::PhonemeEvent> ev = {
      {0, 0.0, "_"}, {8000, 0.5, "a"}, {16000, 1.0, "p"}, {17600, 1.1, "a"}, {25600, 1.6, "_:"}};
  synth::Style st;
  st.amplitude = 1.0;
  st.smoothing = 0.02;
  st.lead = 0.0;
  const auto c = synth::motion_curves(ev, 2.0, 60.0, st, 7);
  ASSERT_EQ(c.size(), 120u);
  const float a_jaw = synth::viseme_of("a").jaw;
  EXPECT_NEAR(c[45][synth::kJaw], a_jaw, 1e-3);  // t = 0.75 s, far from the edges
  EXPECT_NEAR(c[12][synth::kJaw], 0.0, 1e-6);    // t = 0.2 s, silence
  EXPECT_NEAR(c[110][synth::kJaw], 0.0, 1e-3);   // t = 1.83 s, silence
  EXPECT_GT(c[63][synth::kClose], 0.9);          // t = 1.05 s, inside the "p"
  EXPECT_LT(c[63][synth::kJaw], 0.3 * a_jaw);    // the closure shuts the jaw
  for (const auto& w : c) {
    EXPECT_GE(w[synth::kBlink], 0.0f);
    EXPECT_LE(w[synth::kBlink], 1.0f);
    EXPECT_GE(w[synth::kBrow], 0.0f);
  }
  // Same seed -> same curves; another seed -> other blinks/brows, same mouth.
  const auto same = synth::motion_curves(ev, 2.0, 60.0, st, 7);
  const auto other = synth::motion_curves(ev, 2.0, 60.0, st, 8);
  EXPECT_EQ(c, same);
  bool upper_differs = false;
  for (size_t f = 0; f < c.size(); ++f) {
    EXPECT_EQ(c[f][synth::kJaw], other[f][synth::kJaw]);
    upper_differs |= c[f][synth::kBrow] != other[f][synth::kBrow];
  }
  EXPECT_TRUE(upper_differs);
  // Anticipation: with a lead the jaw starts opening earlier.
  st.lead = 0.05;
  const auto lead = synth::motion_curves(ev, 2.0, 60.0, st, 7);
  EXPECT_GT(lead[29][synth::kJaw], c[29][synth::kJaw] + 0.2);  // t = 0.483 s
  EXPECT_THROW(synth::motion_curves(ev, 0.0, 60.0, st, 7), Error);
}

TEST(SynthSpeech, EspeakEventsAndDeterminism) {
  const synth::Voice v{"en+m3", 170, 45, 50};
  const synth::Speech s = synth::synthesize("Please put the blue box on the table.", v);
  EXPECT_EQ(s.sample_rate, 16000);
  EXPECT_GT(s.duration(), 1.0);
  EXPECT_LT(s.duration(), 5.0);
  ASSERT_GT(s.phonemes.size(), 15u);
  std::set<std::string> names;
  for (size_t i = 0; i < s.phonemes.size(); ++i) {
    names.insert(s.phonemes[i].name);
    if (i) {
      EXPECT_GE(s.phonemes[i].sample, s.phonemes[i - 1].sample);
    }
    EXPECT_LE(s.phonemes[i].sample, static_cast<int64_t>(s.samples.size()));
    EXPECT_NEAR(s.phonemes[i].time * 16000, s.phonemes[i].sample, 1.0);
  }
  EXPECT_TRUE(names.count("p") && names.count("b")) << "bilabials in \"Please put the blue box\"";
  const synth::Speech again = synth::synthesize("Please put the blue box on the table.", v);
  EXPECT_EQ(s.samples, again.samples);
  // The rate changes the duration; the pitch changes the samples.
  synth::Voice fast = v, high = v;
  fast.rate = 260;
  high.pitch = 80;
  EXPECT_LT(synth::synthesize("Please put the blue box on the table.", fast).duration(), 0.85 * s.duration());
  EXPECT_NE(synth::synthesize("Please put the blue box on the table.", high).samples, s.samples);
}

TEST(SynthSpeech, UnknownVoicesAndBadParametersAreErrors) {
  auto message = [](const synth::Voice& v) {
    try {
      synth::check_voice(v);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message({"xx-nosuchvoice"}).find("xx-nosuchvoice"), std::string::npos);
  EXPECT_NE(message({"en+nosuchvariant"}).find("nosuchvariant"), std::string::npos);
  EXPECT_NE(message({"en", 500, 50, 50}).find("rate"), std::string::npos);
  EXPECT_NE(message({"en", 170, 101, 50}).find("pitch"), std::string::npos);
  EXPECT_EQ(message({"en-us+f2"}), "");
}

class SynthDataset : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = test::temp_dir("synth_dataset");
    synth::SynthOptions o;
    o.out = dir_;
    o.subjects = 3;
    o.sentences = 21;  // val/test subjects need sentence 21 (VOCASET val/test: 21-40)
    o.heldout = 2;
    o.seed = 5;
    o.quiet = true;
    report_ = new synth::SynthReport(synth::write_synth_dataset(o));
  }
  static void TearDownTestSuite() { delete report_; }
  static data::DatasetSpec spec() {
    data::DatasetSpec s;
    s.data_root = dir_;
    s.train_subjects = {"SynthFace_01"};
    s.val_subjects = {"SynthFace_02"};
    s.test_subjects = {"SynthFace_03"};
    return s;
  }
  static std::string dir_;
  static synth::SynthReport* report_;
};
std::string SynthDataset::dir_;
synth::SynthReport* SynthDataset::report_ = nullptr;

TEST_F(SynthDataset, LoadsThroughTheDatasetLoader) {
  EXPECT_EQ(report_->train_subjects, std::vector<std::string>{"SynthFace_01"});
  EXPECT_EQ(report_->val_subjects, std::vector<std::string>{"SynthFace_02"});
  EXPECT_EQ(report_->test_subjects, std::vector<std::string>{"SynthFace_03"});
  EXPECT_EQ(report_->sequences, 3 * 21 + 2);
  EXPECT_EQ(report_->heldout_stems, (std::vector<std::string>{"SynthFace_01_sentence41", "SynthFace_01_sentence42"}));

  data::Dataset ds(spec());
  const auto& train = ds.samples(data::Split::Train);
  const auto& val = ds.samples(data::Split::Val);
  const auto& test = ds.samples(data::Split::Test);
  ASSERT_EQ(train.size(), 21u);  // sentences 1-21; the held-out 41, 42 are in no split
  ASSERT_EQ(val.size(), 1u);
  ASSERT_EQ(test.size(), 1u);
  EXPECT_EQ(val[0].stem, "SynthFace_02_sentence21");
  for (const auto& s : train) EXPECT_LE(s.sentence, 40);
  EXPECT_TRUE(fs::exists(dir_ + "/vertices_npy/SynthFace_01_sentence41.npy"));
  EXPECT_FALSE(fs::exists(dir_ + "/vertices_npy/SynthFace_02_sentence41.npy"));  // only train subjects

  const int64_t V = report_->num_vertices;
  EXPECT_EQ(ds.vertex_dim(), 3 * V);
  for (const auto* s : {&train[0], &train[20], &val[0], &test[0]}) {
    const io::Array raw = io::read_npy(s->vertices_file);
    ASSERT_EQ(raw.ndim(), 2);
    EXPECT_EQ(raw.dtype, io::DType::F32);
    EXPECT_EQ(raw.shape[1], 3 * V);
    // 60 fps: as many frames as floor(60 * audio seconds) of the 16 kHz wav.
    const io::AudioInfo ai = io::audio_info(s->wav_file);
    EXPECT_EQ(ai.sample_rate, 16000);
    EXPECT_EQ(ai.channels, 1);
    EXPECT_EQ(raw.shape[0], static_cast<int64_t>(std::floor(60.0 * ai.frames / 16000.0)));
    // The loader keeps every second frame.
    const io::Array loaded = ds.load_vertices(*s);
    ASSERT_EQ(loaded.shape[0], (raw.shape[0] + 1) / 2);
    const float* r = raw.ptr<float>();
    const float* l = loaded.ptr<float>();
    for (int64_t f = 0; f < loaded.shape[0]; f += 7)
      ASSERT_EQ(l[f * 3 * V + 5], r[2 * f * 3 * V + 5]);
    // Motion stays near the subject's template (a few cm at most) and starts with closed lips.
    const auto tmpl = ds.template_of(s->subject).to_floats();
    double dmax = 0;
    for (int64_t i = 0; i < raw.shape[0] * 3 * V; ++i) dmax = std::max(dmax, double(std::abs(r[i] - tmpl[i % (3 * V)])));
    EXPECT_GT(dmax, 0.004);
    EXPECT_LT(dmax, 0.03);
  }
  // The template .ply and region files agree with the vertex count.
  const io::Mesh ply = io::read_ply(dir_ + "/synth_face.ply");
  EXPECT_EQ(ply.num_vertices(), V);
  EXPECT_GT(ply.num_faces(), V);
  const auto lve = eval::read_region(dir_ + "/regions/lve.txt", false, V);
  const auto fdd = eval::read_region(dir_ + "/regions/fdd.txt", false, V);
  EXPECT_EQ(lve, synth::make_face({}).lips);
  EXPECT_EQ(fdd, synth::make_face({}).upper_face);
  EXPECT_NE(slurp(dir_ + "/regions/lve.txt").find(", "), std::string::npos);  // CodeTalker's separator
  // Phoneme events are written beside the audio.
  EXPECT_EQ(slurp(dir_ + "/phonemes/SynthFace_01_sentence01.tsv").rfind("sample_16k\ttime_s\tphoneme\n", 0), 0u);
}

TEST_F(SynthDataset, ConfigsHaveTheReleasedKeysAndThisDataset) {
  for (int stage : {1, 2}) {
    const std::string st = std::to_string(stage);
    const io::Config c = io::Config::load(dir_ + "/stage" + st + ".yaml");
    const io::Config ref = io::Config::load(test::source_dir() + "/config/vocaset/stage" + st + ".yaml");
    auto k = c.keys(), rk = ref.keys(), expected = rk;
    // Stage I adds the (optional, not released) mesh-Laplacian term and zero-initialised output layer.
    if (stage == 1) expected.insert(expected.end(), {"laplacian_weight", "laplacian_mesh", "zero_init_output"});
    std::sort(k.begin(), k.end());
    std::sort(expected.begin(), expected.end());
    EXPECT_EQ(k, expected) << "stage " << stage;
    if (stage == 1) {
      EXPECT_EQ(c.section_of("laplacian_weight"), "LOSS");
      EXPECT_TRUE(c.get_bool("zero_init_output"));
    }
    for (const auto& key : rk) EXPECT_EQ(c.section_of(key), ref.section_of(key)) << key;
    EXPECT_EQ(c.get_string("dataset"), "vocaset");
    EXPECT_EQ(c.get_string("data_root"), dir_);
    EXPECT_EQ(c.get_int("in_dim"), 3 * report_->num_vertices);
    EXPECT_EQ(c.get_int("face_quan_num") * c.get_int("zquant_dim"), c.get_int("hidden_size"));
    EXPECT_EQ(c.get_string_list("train_subjects"), report_->train_subjects);
    EXPECT_EQ(c.get_string_list("test_subjects"), report_->test_subjects);
    if (stage == 2) {
      EXPECT_EQ(c.get_int("vertice_dim"), 3 * report_->num_vertices);
    }
  }
  const io::Config demo = io::Config::load(dir_ + "/demo.yaml");
  EXPECT_TRUE(fs::exists(demo.get_string("demo_wav_path"))) << demo.get_string("demo_wav_path");
}

TEST_F(SynthDataset, TemplatesReadByPythonPickle) {
  if (test::run_command("/usr/bin/python3 -c 'import numpy' 2>/dev/null") != 0)
    GTEST_SKIP() << "/usr/bin/python3 with numpy absent";
  const auto tm = io::pickle::load_array_dict(dir_ + "/templates.pkl");
  ASSERT_EQ(tm.size(), 3u);
  std::string out;
  const std::string cmd = "/usr/bin/python3 -c \"import pickle, numpy as np\n"
                          "d = pickle.load(open('" + dir_ + "/templates.pkl', 'rb'), encoding='latin1')\n"
                          "for k in sorted(d): print(k, type(d[k]).__name__, d[k].shape, d[k].dtype, repr(float(d[k].sum())))\"";
  ASSERT_EQ(test::run_command(cmd, &out), 0) << out;
  std::istringstream lines(out);
  for (const auto& [name, arr] : tm) {
    std::string n, type, s0, s1, dtype;
    double sum = 0;
    lines >> n >> type >> s0 >> s1 >> dtype >> sum;
    EXPECT_EQ(n, name);
    EXPECT_EQ(type, "ndarray");
    EXPECT_EQ(s0 + s1, "(" + std::to_string(report_->num_vertices) + ",3)");
    EXPECT_EQ(dtype, "float64");
    const auto d = arr.to_doubles();
    EXPECT_NEAR(sum, std::accumulate(d.begin(), d.end(), 0.0), 1e-9);
  }
}

TEST_F(SynthDataset, MotionAlignsWithAudio) {
  // Mouth opening (upper minus lower central lip vertex) against (a) vowel
  // timing from the eSpeak events and (b) the speech envelope of the wav
  // itself, per 60 fps frame over all train sequences.
  const synth::Face face = synth::make_face({});
  const int64_t V3 = 3 * report_->num_vertices;
  std::vector<double> opening, vowel, envelope;
  data::Dataset ds(spec());
  for (const auto& s : ds.samples(data::Split::Train)) {
    const io::Array m = io::read_npy(s.vertices_file);
    const float* p = m.ptr<float>();
    const io::Audio audio = io::read_audio(s.wav_file);
    std::vector<std::pair<double, std::string>> ev;
    std::istringstream tsv(slurp(dir_ + "/phonemes/" + s.stem + ".tsv"));
    std::string line;
    std::getline(tsv, line);
    while (std::getline(tsv, line)) {
      std::istringstream f(line);
      long long sample;
      double t;
      std::string name;
      f >> sample >> t >> name;
      ev.emplace_back(t, name);
    }
    ASSERT_GT(ev.size(), 5u) << s.stem;
    size_t k = 0;
    for (int64_t f = 0; f < m.shape[0]; ++f) {
      const double t = f / 60.0;
      while (k + 1 < ev.size() && ev[k + 1].first <= t) ++k;
      opening.push_back(p[f * V3 + 3 * face.upper_lip_mid + 1] - p[f * V3 + 3 * face.lower_lip_mid + 1]);
      vowel.push_back(t >= ev[k].first && synth::is_vowel(ev[k].second) ? 1.0 : 0.0);
      double e = 0;
      const int64_t c = static_cast<int64_t>(t * 16000), w = 400;  // +-25 ms
      for (int64_t i = std::max<int64_t>(0, c - w); i < std::min<int64_t>(audio.samples.size(), c + w); ++i)
        e += audio.samples[i] * audio.samples[i];
      envelope.push_back(std::sqrt(e / (2 * w)));
    }
  }
  const double r_vowel = pearson(opening, vowel), r_env = pearson(opening, envelope);
  std::cout << "[ synth ] corr(mouth opening, vowel) = " << r_vowel << ", corr(mouth opening, speech RMS) = " << r_env
            << " over " << opening.size() << " frames\n";
  EXPECT_GT(r_vowel, 0.5);
  EXPECT_GT(r_env, 0.3);
  // Shifting the audio by 0.5 s destroys the relation (it is alignment, not a bias).
  std::vector<double> shifted(envelope.size());
  for (size_t i = 0; i < envelope.size(); ++i) shifted[i] = envelope[(i + 30) % envelope.size()];
  EXPECT_LT(pearson(opening, shifted), r_env - 0.2);
}

TEST(SynthDatasetWrite, DeterministicForASeed) {
  synth::SynthOptions o;
  o.subjects = 3;
  o.sentences = 1;
  o.heldout = 0;
  o.quiet = true;
  o.out = test::temp_dir("synth_det_a");
  synth::write_synth_dataset(o);
  const std::string a = o.out;
  o.out = test::temp_dir("synth_det_b");
  synth::write_synth_dataset(o);
  const std::string b = o.out;
  o.out = test::temp_dir("synth_det_c");
  o.seed = 99;
  synth::write_synth_dataset(o);
  const std::string c = o.out;
  for (const char* f : {"/templates.pkl", "/vertices_npy/SynthFace_02_sentence01.npy", "/wav/SynthFace_02_sentence01.wav",
                        "/synth_face.ply", "/regions/lve.txt", "/phonemes/SynthFace_03_sentence01.tsv"})
    EXPECT_EQ(slurp(a + f), slurp(b + f)) << f;
  EXPECT_NE(slurp(a + "/templates.pkl"), slurp(c + "/templates.pkl"));
  EXPECT_NE(slurp(a + "/vertices_npy/SynthFace_02_sentence01.npy"), slurp(c + "/vertices_npy/SynthFace_02_sentence01.npy"));
}

TEST(SynthDatasetWrite, BadInputIsAClearErrorAndWritesNothing) {
  const std::string dir = test::temp_dir("synth_bad");
  synth::SynthOptions o;
  o.subjects = 3;
  o.sentences = 1;
  o.quiet = true;
  // Unwritable output: a folder below a regular file.
  const std::string file = dir + "/plain_file";
  io::write_file_atomic(file, "x", 1);
  o.out = file + "/data";
  try {
    synth::write_synth_dataset(o);
    ADD_FAILURE() << "no error for an output below a regular file";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find(o.out), std::string::npos) << e.what();
  }
  // Unknown voice: an error naming it, before any file is written.
  o.out = dir + "/voices";
  o.voices = {"en+m3", "en+nosuchvariant"};
  try {
    synth::write_synth_dataset(o);
    ADD_FAILURE() << "no error for an unknown voice";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("nosuchvariant"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(o.out));
  o.voices.clear();
  o.subjects = 2;
  EXPECT_THROW(synth::write_synth_dataset(o), Error);
  o.subjects = 3;
  o.sentences = 41;
  EXPECT_THROW(synth::write_synth_dataset(o), Error);
  EXPECT_FALSE(fs::exists(o.out));
}

TEST(SynthConfig, CommittedConfigsMatchTheGenerator) {
  const std::string root = test::source_dir() + "/config/synth/";
  const synth::ConfigParams p = synth::config_params(synth::SynthOptions{});
  EXPECT_EQ(slurp(root + "stage1.yaml"), synth::config_yaml(1, p)) << "regenerate config/synth/stage1.yaml";
  EXPECT_EQ(slurp(root + "stage2.yaml"), synth::config_yaml(2, p)) << "regenerate config/synth/stage2.yaml";
  EXPECT_EQ(slurp(root + "demo.yaml"), synth::demo_yaml(p)) << "regenerate config/synth/demo.yaml";
  const io::Config s1 = io::Config::load(root + "stage1.yaml"), s2 = io::Config::load(root + "stage2.yaml");
  // As written (the loader makes them absolute: relative to the checkout, the released layout).
  EXPECT_EQ(s1.as_written("data_root").s, "data/synth");
  EXPECT_EQ(s1.get_string("data_root"), test::source_dir() + "/data/synth");
  EXPECT_EQ(slurp(root + "wav2vec2/config.json"), synth::wav2vec2_config_json()) << "regenerate config/synth/wav2vec2";
  EXPECT_EQ(s1.get_string_list("train_subjects").size(), 6u);
  // About 2400 (stage I, the learning rate x0.4 five times) and 1500 (stage II) steps of batch 1.
  const double seqs = 6.0 * 40.0;
  EXPECT_NEAR(seqs * s1.get_int("epochs"), 2400, 150);
  EXPECT_EQ(s1.get_int("epochs") / s1.get_int("step_size"), 5);
  EXPECT_NEAR(seqs * s2.get_int("epochs"), 1500, 150);
  EXPECT_EQ(s2.as_written("wav2vec2model_path").s, "config/synth/wav2vec2");
  EXPECT_EQ(s2.as_written("vqvae_pretrained_path").s, "models/synth_stage1.pth.tar");
  EXPECT_EQ(s2.get_int("hidden_size"), s2.get_int("face_quan_num") * s2.get_int("zquant_dim"));
  const io::Config demo = io::Config::load(root + "demo.yaml");
  const io::Config ref = io::Config::load(test::source_dir() + "/config/vocaset/demo.yaml");
  auto k = demo.keys(), rk = ref.keys();
  std::sort(k.begin(), k.end());
  std::sort(rk.begin(), rk.end());
  EXPECT_EQ(k, rk);
}

TEST(SynthConfig, TinyWav2Vec2Architecture) {
  const auto j = nlohmann::json::parse(slurp(test::source_dir() + "/config/synth/wav2vec2/config.json"));
  const auto hidden = j.at("hidden_size").get<int64_t>();
  EXPECT_LE(hidden, 128);
  EXPECT_EQ(hidden % j.at("num_attention_heads").get<int64_t>(), 0);
  EXPECT_EQ(hidden % j.at("num_conv_pos_embedding_groups").get<int64_t>(), 0);
  EXPECT_EQ(j.at("num_conv_pos_embeddings").get<int64_t>(), 128);
  EXPECT_EQ(j.at("conv_kernel").get<std::vector<int64_t>>(), (std::vector<int64_t>{10, 3, 3, 3, 3, 2, 2}));
  EXPECT_EQ(j.at("conv_stride").get<std::vector<int64_t>>(), (std::vector<int64_t>{5, 2, 2, 2, 2, 2, 2}));
  EXPECT_EQ(j.at("conv_dim").get<std::vector<int64_t>>().size(), 7u);
  EXPECT_EQ(j.at("feat_extract_norm").get<std::string>(), "group");
  EXPECT_EQ(j.at("num_hidden_layers").get<int64_t>(), 2);
}
