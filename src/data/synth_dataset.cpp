// Writes the synthetic dataset (layout in synth.h) and its configs.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include "codetalker/data/synth.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "codetalker/progress.h"
#include "synth_random.h"

namespace fs = std::filesystem;

namespace codetalker::data::synth {

namespace {

constexpr double kFps = 60.0;  // VOCASET capture rate; the loader keeps every 2nd frame
constexpr int kMaxSentences = 40;
constexpr int kMaxHeldout = 8;
constexpr double kLaplacianWeight = 4.0;  // stage I's mesh-Laplacian term for this data (models/README.md)

// Base voices of the subjects, before the per-subject pitch/rate jitter.
const Voice kVoices[] = {
    {"en+m3", 165, 45, 50},    {"en+f3", 175, 62, 60},    {"en-us+m1", 155, 40, 45},
    {"en-us+f2", 180, 66, 55}, {"en+m7", 150, 36, 40},    {"en+f4", 170, 70, 65},
    {"en-us+m5", 160, 48, 50}, {"en+f1", 185, 58, 60},
};

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string subject_name(int i) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "SynthFace_%02d", i + 1);
  return buf;
}
std::string stem_of(const std::string& subject, int sentence) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "_sentence%02d", sentence);
  return subject + buf;
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
  return s;
}

void validate(const SynthOptions& o) {
  if (o.subjects < 3 || o.subjects > 99)
    throw Error("synth-data: --subjects must be in [3, 99] (train subjects, then one val and one test subject)");
  if (o.sentences < 1 || o.sentences > kMaxSentences)
    throw Error("synth-data: --sentences must be in [1, 40] (the VOCASET splits use sentences 1-40)");
  if (o.heldout < 0 || o.heldout > kMaxHeldout) throw Error("synth-data: --heldout must be in [0, 8]");
  if (o.out.empty()) throw Error("synth-data: empty output folder");
}

void make_dir(const fs::path& p, const std::string& out) {
  std::error_code ec;
  fs::create_directories(p, ec);
  if (ec || !fs::is_directory(p))
    throw FormatError(p.string(), "cannot create the output folder" + (ec ? ": " + ec.message() : std::string()) +
                                      (out != p.string() ? " (synth-data --out " + out + ")" : ""));
}

void write_text(const fs::path& p, const std::string& text) {
  io::write_file_atomic(p.string(), text.data(), text.size());
}

std::string region_text(const std::vector<int64_t>& idx) {
  std::string s;
  for (size_t i = 0; i < idx.size(); ++i) s += (i ? ", " : "") + std::to_string(idx[i]);
  return s + "\n";
}

std::string phoneme_tsv(const Speech& sp) {
  std::string s = "sample_16k\ttime_s\tphoneme\n";
  char buf[96];
  for (const auto& e : sp.phonemes) {
    std::snprintf(buf, sizeof buf, "%lld\t%.6f\t", static_cast<long long>(e.sample), e.time);
    s += buf + e.name + "\n";
  }
  return s;
}

int64_t epochs_for(int64_t steps, int64_t sequences) {
  return std::max<int64_t>(1, static_cast<int64_t>(std::llround(static_cast<double>(steps) / std::max<int64_t>(1, sequences))));
}

}  // namespace

std::vector<SubjectInfo> plan_subjects(const SynthOptions& o) {
  validate(o);
  std::vector<SubjectInfo> subs;
  for (int i = 0; i < o.subjects; ++i) {
    SubjectInfo s;
    s.name = subject_name(i);
    Rng r(o.seed, 4000 + static_cast<uint64_t>(i));
    const int nv = static_cast<int>(sizeof kVoices / sizeof kVoices[0]);
    if (!o.voices.empty()) {
      s.voice = kVoices[i % nv];
      s.voice.name = o.voices[static_cast<size_t>(i) % o.voices.size()];
    } else {
      s.voice = kVoices[i % nv];
    }
    s.voice.pitch = std::clamp(s.voice.pitch + static_cast<int>(std::lround(r.uniform(-6, 6))), 0, 100);
    s.voice.rate = std::clamp(s.voice.rate + static_cast<int>(std::lround(r.uniform(-12, 12))), 80, 449);
    s.style = subject_style(o.seed, i);
    s.shape = subject_shape(o.seed, i);
    s.split = i < o.subjects - 2 ? "train" : i == o.subjects - 2 ? "val" : "test";
    subs.push_back(std::move(s));
  }
  return subs;
}

ConfigParams config_params(const SynthOptions& o) {
  ConfigParams p;
  p.data_root = o.out;
  p.laplacian_mesh = (fs::path(o.out) / "synth_face.ply").string();
  for (const auto& s : plan_subjects(o))
    (s.split == "train" ? p.train_subjects : s.split == "val" ? p.val_subjects : p.test_subjects).push_back(s.name);
  p.vertex_dim = static_cast<int64_t>(make_face(FaceShape{}).mesh.vertices.size());
  p.train_sequences = static_cast<int64_t>(p.train_subjects.size()) * o.sentences;
  return p;
}

const std::string& wav2vec2_config_json() {
  static const std::string json = R"JSON({
  "_comment": "Tiny wav2vec 2.0 architecture for the synthetic demo model (trained from scratch in stage II; no pretrained weights). Same layout as facebook/wav2vec2-base-960h with small widths.",
  "architectures": ["Wav2Vec2ForCTC"],
  "model_type": "wav2vec2",
  "activation_dropout": 0.0,
  "apply_spec_augment": true,
  "attention_dropout": 0.1,
  "conv_bias": false,
  "conv_dim": [64, 64, 64, 64, 64, 64, 64],
  "conv_kernel": [10, 3, 3, 3, 3, 2, 2],
  "conv_stride": [5, 2, 2, 2, 2, 2, 2],
  "do_stable_layer_norm": false,
  "feat_extract_activation": "gelu",
  "feat_extract_dropout": 0.0,
  "feat_extract_norm": "group",
  "feat_proj_dropout": 0.1,
  "final_dropout": 0.1,
  "hidden_act": "gelu",
  "hidden_dropout": 0.1,
  "hidden_size": 64,
  "initializer_range": 0.02,
  "intermediate_size": 128,
  "layer_norm_eps": 1e-05,
  "layerdrop": 0.0,
  "mask_feature_length": 10,
  "mask_feature_prob": 0.0,
  "mask_time_length": 10,
  "mask_time_prob": 0.05,
  "num_attention_heads": 4,
  "num_conv_pos_embedding_groups": 16,
  "num_conv_pos_embeddings": 128,
  "num_feat_extract_layers": 7,
  "num_hidden_layers": 2,
  "pad_token_id": 0,
  "vocab_size": 32
}
)JSON";
  return json;
}

void ConfigParams::dataset_folder_paths() {
  data_root = ".";
  laplacian_mesh = "synth_face.ply";
  wav2vec2 = "wav2vec2";
  stage1_checkpoint = "runs/stage1/model/model.pth.tar";
  stage2_checkpoint = "runs/stage2/model/model.pth.tar";
  save_prefix = "runs/stage";
  test_paths = true;
}

std::string config_yaml(int stage, const ConfigParams& p) {
  if (stage != 1 && stage != 2) throw Error("config_yaml: stage must be 1 or 2");
  const int64_t epochs = epochs_for(stage == 1 ? 2400 : 1500, p.train_sequences);
  // Stage I: the learning rate x0.4 five times (1e-3 down to 1e-5 .. 3e-5).
  const int64_t step = stage == 1 ? std::max<int64_t>(1, epochs / 5) : 100;
  std::ostringstream y;
  y << "# Tiny CodeTalker config for the synthetic dataset (codetalker synth-data).\n"
    << "# Same architecture as config/vocaset/stage" << stage << ".yaml, small sizes; epochs give about "
    << (stage == 1 ? 2400 : 1500) << " steps\n# (" << p.train_sequences << " train sequences x " << epochs
    << " epochs, batch 1).\n";
  if (stage == 1)
    y << "# The learning rate falls x0.4 every " << step << " epochs: with the zero-initialised output layer\n"
      << "# (TRAIN below), the final learning rate sets how much frame-to-frame noise the decoder leaves\n"
      << "# on the skin (models/README.md).\n";
  y << "DATA:\n  dataset: vocaset\n  data_root: " << p.data_root << "\n  wav_path: wav\n"
    << "  vertices_path: vertices_npy\n  template_file: templates.pkl\n"
    << "  read_audio: " << (stage == 1 ? "False" : "True") << "\n"
    << "  train_subjects: " << join(p.train_subjects, " ") << "\n"
    << "  val_subjects: " << join(p.val_subjects, " ") << "\n"
    << "  test_subjects: " << join(p.test_subjects, " ") << "\n\n";
  if (stage == 1)
    y << "LOSS:\n  quant_loss_weight: 1.0\n"
      << "  # Not in the released recipe (default 0): keeps the decoded displacement smooth over the skin\n"
      << "  # (models/README.md).\n"
      << "  laplacian_weight: " << kLaplacianWeight << "\n  laplacian_mesh: " << p.laplacian_mesh << "\n\n";
  else
    y << "LOSS:\n  loss: MSE\n  motion_weight: 1.0\n  reg_weight: 1.0\n\n";
  y << "NETWORK:\n  arch: " << (stage == 1 ? "stage1_vocaset" : "stage2") << "\n  in_dim: " << p.vertex_dim
    << "\n  hidden_size: 64\n  num_hidden_layers: 2\n  num_attention_heads: 4\n  intermediate_size: 128\n"
    << "  window_size: 1\n  quant_factor: 0\n  face_quan_num: 4\n  neg: 0.2\n";
  if (stage == 2) y << "  autoencoder: stage1_vocaset\n";
  y << "  INaffine: False\n";
  if (stage == 2) y << "  style_emb_method: nnemb\n";
  y << "\nVQuantizer:\n  n_embed: 64\n  zquant_dim: 16\n\n";
  if (stage == 2)
    y << "PREDICTOR:\n  feature_dim: 64\n  vertice_dim: " << p.vertex_dim << "\n  device: cpu\n  period: 30\n"
      << "  vqvae_pretrained_path: " << p.stage1_checkpoint << "\n"
      << "  wav2vec2model_path: " << p.wav2vec2 << "\n  teacher_forcing: True\n  num_layers: 2\n  n_head: 4\n\n";
  const int64_t eval_freq = std::max<int64_t>(1, epochs / 3);
  y << "TRAIN:\n  use_sgd: False\n  sync_bn: False\n  train_gpu: [0]\n  workers: 0\n  batch_size: 1\n"
    << "  batch_size_val: 1\n  base_lr: " << (stage == 1 ? "0.001" : "0.0005") << "\n"
    << "  StepLR: " << (stage == 1 ? "True" : "False") << "\n  warmup_steps: 1\n  adaptive_lr: False\n"
    << "  factor: 0.3\n  patience: 3\n  threshold: 0.0001\n  poly_lr: False\n  epochs: " << epochs << "\n"
    << "  step_size: " << step << "\n  gamma: " << (stage == 1 ? "0.4" : "0.5") << "\n  start_epoch: 0\n  power: 0.9\n  momentum: 0.9\n"
    << "  weight_decay: 0.002\n";
  if (stage == 1)
    y << "  # Not in the released recipe (default False): the decoder's output layer starts at zero\n"
      << "  # (models/README.md).\n  zero_init_output: True\n";
  y << "  manual_seed: 131\n  print_freq: 10\n  save_freq: 1\n"
    << "  save_path: " << p.save_prefix << stage << "\n\n  weight:\n  resume:\n  evaluate: True\n"
    << "  eval_freq: " << eval_freq << "\n\n";
  y << "Distributed:\n  dist_url: tcp://127.0.0.1:6701\n  dist_backend: 'nccl'\n"
    << "  multiprocessing_distributed: True\n  world_size: 1\n  rank: 0\n\n";
  const std::string run = p.save_prefix + std::to_string(stage);
  y << "TEST:\n  test_workers: 0\n  test_gpu: [0]\n  test_batch_size: 1\n  save: True\n  model_path:"
    << (p.test_paths ? " " + run + "/model/model.pth.tar" : "") << "\n  save_folder:"
    << (p.test_paths ? " " + run + "/result" : "") << "\n";
  return y.str();
}

std::string demo_yaml(const ConfigParams& p) {
  std::string s2 = config_yaml(2, p);
  // The demo config: DATA without splits beyond train, NETWORK/VQuantizer/PREDICTOR as stage 2, DEMO.
  std::ostringstream y;
  y << "# Demo config for the bundled synthetic model (codetalker predict / demo).\n"
    << "DATA:\n  dataset: vocaset\n  data_root: " << p.data_root << "\n  wav_path: wav\n"
    << "  vertices_path: vertices_npy\n  template_file: templates.pkl\n"
    << "  train_subjects: " << join(p.train_subjects, " ") << "\n\n";
  const auto net = s2.find("NETWORK:"), train = s2.find("TRAIN:");
  y << s2.substr(net, train - net);
  const std::string test = p.test_subjects.empty() ? "" : p.test_subjects.front();
  y << "DEMO:\n  model_path: " << p.stage2_checkpoint << "\n  condition: "
    << (p.train_subjects.empty() ? "" : p.train_subjects.front()) << "\n  subject: " << test
    << "\n  demo_wav_path: " << p.data_root << "/wav/" << stem_of(test, 21) << ".wav\n"
    << "  demo_output_path: demo/output/\n  demo_npy_save_folder: demo/npy/\n  fps: 30\n"
    << "  background_black: True\n";
  return y.str();
}

void write_configs(const SynthOptions& o, const std::string& dir) {
  const ConfigParams p = config_params(o);
  make_dir(dir, dir);
  write_text(fs::path(dir) / "stage1.yaml", config_yaml(1, p));
  write_text(fs::path(dir) / "stage2.yaml", config_yaml(2, p));
  write_text(fs::path(dir) / "demo.yaml", demo_yaml(p));
}

std::string SynthReport::summary() const {
  std::ostringstream s;
  s << "synthetic dataset: " << out << "\n"
    << "  subjects: " << subjects.size() << " (train " << join(train_subjects, " ") << "; val "
    << join(val_subjects, " ") << "; test " << join(test_subjects, " ") << ")\n"
    << "  vertices: " << num_vertices << " (vertex_dim " << num_vertices * 3 << ")\n"
    << "  sequences: " << sequences << ", frames at 60 fps: " << frames60 << ", audio: " << std::fixed;
  s.precision(1);
  s << audio_seconds << " s\n";
  s << "  held-out sequences (sentences 41+ of train subjects, in no VOCASET split): " << heldout_stems.size()
    << "\n";
  s.precision(2);
  s << "  time: speech " << seconds_speech << " s, motion " << seconds_motion << " s, writing " << seconds_write
    << " s\n";
  s << "  configs: " << out << "/stage1.yaml, " << out << "/stage2.yaml, " << out << "/demo.yaml\n";
  return s.str();
}

SynthReport write_synth_dataset(const SynthOptions& o) {
  const std::vector<SubjectInfo> subs = plan_subjects(o);
  const auto& texts = sentence_texts();
  if (static_cast<int>(texts.size()) < kMaxSentences + o.heldout) throw Error("synth-data: too few built-in texts");
  for (const auto& s : subs) check_voice(s.voice);  // before anything is written

  const fs::path root(o.out);
  make_dir(root, o.out);
  for (const char* sub : {"wav", "vertices_npy", "phonemes", "regions", "faces", "wav2vec2"}) make_dir(root / sub, o.out);

  SynthReport rep;
  rep.out = o.out;
  rep.subjects = subs;
  std::vector<Face> faces;
  std::map<std::string, io::Array> templates;
  for (const auto& s : subs) {
    faces.push_back(make_face(s.shape));
    const auto& v = faces.back().mesh.vertices;
    std::vector<double> d(v.begin(), v.end());
    templates[s.name] = io::Array::from_doubles(d, {static_cast<int64_t>(v.size() / 3), 3});
    (s.split == "train" ? rep.train_subjects : s.split == "val" ? rep.val_subjects : rep.test_subjects)
        .push_back(s.name);
  }
  rep.num_vertices = faces.front().mesh.num_vertices();

  struct Job { int subject, sentence; };
  std::vector<Job> jobs;
  for (int i = 0; i < o.subjects; ++i) {
    for (int k = 1; k <= o.sentences; ++k) jobs.push_back({i, k});
    if (subs[i].split == "train")
      for (int k = kMaxSentences + 1; k <= kMaxSentences + o.heldout; ++k) jobs.push_back({i, k});
  }

  Progress progress("synth-data", static_cast<int64_t>(jobs.size()), "sequences", o.quiet);
  for (size_t j = 0; j < jobs.size(); ++j) {
    const auto [si, k] = jobs[j];
    const SubjectInfo& s = subs[si];
    const std::string stem = stem_of(s.name, k);
    auto t0 = Clock::now();
    const Speech sp = synthesize(texts[static_cast<size_t>(k - 1)], s.voice);
    rep.seconds_speech += since(t0);
    t0 = Clock::now();
    const uint64_t mseed = splitmix64(o.seed) ^ (static_cast<uint64_t>(si) * 1000 + static_cast<uint64_t>(k));
    const io::Array motion = animate(faces[si], motion_curves(sp.phonemes, sp.duration(), kFps, s.style, mseed));
    rep.seconds_motion += since(t0);
    t0 = Clock::now();
    io::write_wav((root / "wav" / (stem + ".wav")).string(), sp.samples, sp.sample_rate);
    io::write_npy((root / "vertices_npy" / (stem + ".npy")).string(), motion);
    write_text(root / "phonemes" / (stem + ".tsv"), phoneme_tsv(sp));
    rep.seconds_write += since(t0);
    rep.sequences += 1;
    rep.frames60 += motion.shape[0];
    rep.audio_seconds += sp.duration();
    if (k > kMaxSentences) rep.heldout_stems.push_back(stem);
    progress.update(static_cast<int64_t>(j + 1), stem);
  }
  progress.finish();

  auto t0 = Clock::now();
  io::pickle::save_array_dict((root / "templates.pkl").string(), templates);
  io::write_ply((root / "synth_face.ply").string(), make_face(FaceShape{}).mesh);
  for (size_t i = 0; i < subs.size(); ++i) io::write_ply((root / "faces" / (subs[i].name + ".ply")).string(), faces[i].mesh);
  write_text(root / "regions" / "lve.txt", region_text(faces.front().lips));
  write_text(root / "regions" / "fdd.txt", region_text(faces.front().upper_face));
  write_text(root / "wav2vec2" / "config.json", wav2vec2_config_json());
  ConfigParams p;
  p.dataset_folder_paths();
  p.train_subjects = rep.train_subjects;
  p.val_subjects = rep.val_subjects;
  p.test_subjects = rep.test_subjects;
  p.vertex_dim = rep.num_vertices * 3;
  p.train_sequences = static_cast<int64_t>(rep.train_subjects.size()) * o.sentences;
  write_text(root / "stage1.yaml", config_yaml(1, p));
  write_text(root / "stage2.yaml", config_yaml(2, p));
  write_text(root / "demo.yaml", demo_yaml(p));
  std::string heldout = "# Held-out sequences: sentences 41+ of the train subjects (texts unseen in 1-40).\n";
  for (const auto& st : rep.heldout_stems) heldout += st + "\n";
  write_text(root / "heldout.txt", heldout);
  rep.seconds_write += since(t0);
  return rep;
}

std::string bench_synth(int n, uint64_t seed) {
  SynthOptions o;
  o.seed = seed;
  const auto subs = plan_subjects(o);
  const auto& texts = sentence_texts();
  n = std::clamp(n, 1, kMaxSentences);
  auto t0 = Clock::now();
  const Face face = make_face(subs[0].shape);
  const double t_face = since(t0);
  double t_speech = 0, t_motion = 0, t_npy = 0, audio = 0;
  int64_t frames = 0;
  for (int k = 1; k <= n; ++k) {
    t0 = Clock::now();
    const Speech sp = synthesize(texts[static_cast<size_t>(k - 1)], subs[0].voice);
    t_speech += since(t0);
    t0 = Clock::now();
    const io::Array m = animate(face, motion_curves(sp.phonemes, sp.duration(), kFps, subs[0].style, seed + k));
    t_motion += since(t0);
    t0 = Clock::now();
    const size_t bytes = io::npy_bytes(m).size();
    (void)bytes;
    t_npy += since(t0);
    audio += sp.duration();
    frames += m.shape[0];
  }
  std::ostringstream s;
  char buf[160];
  std::snprintf(buf, sizeof buf, "synth-data benchmark: %d sequences, %.1f s audio, %lld frames (60 fps), V=%lld\n", n,
                audio, static_cast<long long>(frames), static_cast<long long>(face.mesh.num_vertices()));
  s << buf;
  s << "phase            total_s   ms/sequence   x_realtime\n";
  auto row = [&](const char* name, double t) {
    std::snprintf(buf, sizeof buf, "%-15s %8.3f %13.2f %12.1f\n", name, t, 1000 * t / n, t > 0 ? audio / t : 0.0);
    s << buf;
  };
  row("make_face", t_face);
  row("espeak+resample", t_speech);
  row("motion+animate", t_motion);
  row("npy encode", t_npy);
  return s.str();
}

}  // namespace codetalker::data::synth
