// A synthetic talking-face dataset in the VOCASET layout, made
// entirely by the project: speech from eSpeak NG with its phoneme events, a
// procedurally generated head (skull, jaw, neck, ears, eyelids over eyeballs,
// nose, lips with volume around a mouth slit that the jaw opens, a mouth
// cavity, chin, cheeks) with different proportions per subject, and vertex
// motion driven by phoneme -> viseme targets blended with co-articulation,
// per-subject style, blinks and brow motion, every channel a smooth field over
// the skin. Everything is deterministic for a seed.
//
//   <out>/wav/<subject>_sentenceNN.wav           16 kHz mono PCM16
//   <out>/vertices_npy/<subject>_sentenceNN.npy  (T60, V*3) float32 at 60 fps
//   <out>/phonemes/<subject>_sentenceNN.tsv      eSpeak phoneme events (16 kHz sample, seconds, name)
//   <out>/templates.pkl                          subject -> (V, 3) float64 (protocol-2 pickle)
//   <out>/synth_face.ply                         template mesh (faces for rendering)
//   <out>/faces/<subject>.ply                    each subject's rest face
//   <out>/regions/lve.txt, regions/fdd.txt       lip / upper-face vertex indices (0-based, ", ")
//   <out>/stage1.yaml, <out>/stage2.yaml          configs for this dataset (released key set; every
//                                                path relative to <out>: runs go to <out>/runs/stage{1,2})
//   <out>/wav2vec2/config.json                   the speech-encoder architecture stage2.yaml names
//
// Sentences 1..N (N <= 40) are written for every subject, so the VOCASET
// split rules apply (train 1-40, val/test 21-40). Train subjects also get
// held-out sentences 41..40+K whose texts no subject speaks in 1..40; no
// VOCASET split reads them, so they measure generalisation to new sentences
// of seen subjects.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "codetalker/io/array.h"
#include "codetalker/io/mesh.h"

namespace codetalker::data::synth {

// ---------------------------------------------------------------- speech ----

struct Voice {
  std::string name = "en";  // eSpeak voice, optionally "+variant" ("en+f3", "en-us+m3")
  int rate = 170;           // words per minute, [80, 449] (>= 450 breaks the event alignment)
  int pitch = 50;           // 0..100
  int range = 50;           // pitch range 0..100
};

struct PhonemeEvent {
  int64_t sample = 0;  // start, in samples of the 16 kHz audio
  double time = 0.0;   // start in seconds
  std::string name;    // eSpeak phoneme mnemonic ("aI", "p", "_:" for a pause)
};

struct Speech {
  std::vector<float> samples;  // 16 kHz mono in [-1, 1]
  int sample_rate = 16000;
  std::vector<PhonemeEvent> phonemes;  // sorted by sample
  double duration() const { return static_cast<double>(samples.size()) / sample_rate; }
};

// Throws Error naming the voice when its base voice or its variant is unknown
// (eSpeak itself silently falls back to the base voice for unknown variants),
// or when rate/pitch/range are out of range.
void check_voice(const Voice& v);
// Synthesises `text` (22050 Hz from eSpeak, resampled to 16 kHz with
// io::resample; event positions scaled accordingly). One eSpeak engine per
// process: calls are serialised by a mutex. Deterministic for equal inputs.
Speech synthesize(const std::string& text, const Voice& v);
// The built-in sentence texts (at least 48); sentence k uses text k-1.
const std::vector<std::string>& sentence_texts();

// ------------------------------------------------------------------ face ----

// Per-subject shape parameters (metres; the default is the unscaled head). The
// topology never changes.
struct FaceShape {
  double width = 0.150, height = 0.236, depth = 0.200;  // head size: scales x, y, z of the default head
  double nose = 0.022, nose_width = 1.0;  // nose tip protrusion; bridge/tip width factor
  double lips = 0.0070, chin = 0.006, brow = 0.004, eye_depth = 0.008, cheeks = 0.004;
  double jaw_taper = 0.04;  // narrowing (> 0) or widening (< 0) of the lower face
};

// The motion channels of the face rig, each a smooth per-vertex displacement
// field: jaw rotation, lip rounding, spreading (with the cheeks), closure
// (lip press), blink, brow raise, and the upper lip raised / the lower lip
// tucked up and back on their own.
enum Channel : int { kJaw = 0, kRound, kSpread, kClose, kBlink, kBrow, kUpperLip, kLowerLip, kNumChannels };
const char* channel_name(int c);

struct Face {
  io::Mesh mesh;                      // rest shape (lips closed), faces shared by all subjects
  std::vector<std::vector<float>> fields;  // kNumChannels fields of V*3 (displacement for weight 1)
  std::vector<int64_t> lips;          // lip vertices (LVE region)
  std::vector<int64_t> upper_face;    // forehead, brows, eyes (FDD region)
  // Vertex pairs on the mouth seam (upper lip, lower lip) that coincide at rest.
  std::vector<std::pair<int64_t, int64_t>> mouth_seam;
  int64_t upper_lip_mid = -1, lower_lip_mid = -1;  // the central seam pair
};

Face make_face(const FaceShape& shape);
// Rest mesh plus sum_c weights[c] * fields[c], written to out (V*3).
void deform(const Face& face, const std::array<float, kNumChannels>& weights, float* out);
// Random plausible shape for subject `index` (deterministic for seed).
FaceShape subject_shape(uint64_t seed, int index);

// ---------------------------------------------------------------- motion ----

struct Viseme {
  float jaw = 0, round = 0, spread = 0, close = 0;
  float upper_lip = 0, lower_lip = 0;  // upper lip raised (sh, r), lower lip tucked under the teeth (f, v)
};
// The viseme target of an eSpeak phoneme mnemonic (pauses and unknown -> rest).
Viseme viseme_of(const std::string& phoneme);
bool is_vowel(const std::string& phoneme);

struct Style {
  double amplitude = 1.0;   // scales jaw/round/spread
  double smoothing = 0.035; // co-articulation Gaussian sigma, seconds
  double lead = 0.025;      // visemes anticipate the audio by this many seconds
  double blink_interval = 3.5;  // mean seconds between blinks
  double brow = 0.4;        // brow motion amplitude
};
Style subject_style(uint64_t seed, int index);

// Channel weights (T, kNumChannels) at `fps` for a clip of `duration` seconds.
// `seed` drives the blink times and brow motion only.
std::vector<std::array<float, kNumChannels>> motion_curves(const std::vector<PhonemeEvent>& phonemes,
                                                           double duration, double fps,
                                                           const Style& style, uint64_t seed);
// (T, V*3) float32 animation of `face` for the curves.
io::Array animate(const Face& face, const std::vector<std::array<float, kNumChannels>>& curves);

// --------------------------------------------------------------- dataset ----

struct SynthOptions {
  std::string out = "data/synth";
  int subjects = 8;        // >= 3: all but two train, then one val, one test subject
  int sentences = 40;      // 1..40 per subject
  int heldout = 4;         // held-out sentences 41.. per train subject (0..8)
  uint64_t seed = 1;
  std::vector<std::string> voices;  // optional, one per subject (cycled); default built-in list
  bool quiet = false;
};

struct SubjectInfo {
  std::string name;  // "SynthFace_01"
  Voice voice;
  Style style;
  FaceShape shape;
  std::string split;  // "train", "val", "test"
};

struct SynthReport {
  std::string out;
  std::vector<SubjectInfo> subjects;
  std::vector<std::string> train_subjects, val_subjects, test_subjects;
  std::vector<std::string> heldout_stems;  // the held-out sequences (sentences 41..)
  int64_t num_vertices = 0;
  int64_t sequences = 0, frames60 = 0;
  double audio_seconds = 0;
  double seconds_speech = 0, seconds_motion = 0, seconds_write = 0;  // wall time per phase
  std::string summary() const;
};

// The subjects, voices, styles and split of a generation (no files written).
std::vector<SubjectInfo> plan_subjects(const SynthOptions& o);
// Writes the whole dataset. Every file is written atomically; rerunning
// overwrites. Throws FormatError naming `out` when it cannot be created/written,
// Error for bad options or unknown voices (checked before anything is written).
SynthReport write_synth_dataset(const SynthOptions& o);

// The stage-1 / stage-2 / demo YAML text for a generation: the released key
// set of config/vocaset/*.yaml with tiny sizes; epochs chosen so that
// (#train sequences x epochs) is about 3000 steps (stage I) and 1500 (stage II).
// The configs' paths are relative to the config file's folder (io/config.h): the defaults are
// config/synth/'s (the released layout: relative to the checkout); a dataset folder's own
// configs use dataset_folder_paths().
struct ConfigParams {
  std::string data_root = "data/synth";
  std::string laplacian_mesh = "data/synth/synth_face.ply";
  std::string wav2vec2 = "config/synth/wav2vec2";
  std::string stage1_checkpoint = "models/synth_stage1.pth.tar";  // stage II's vqvae_pretrained_path
  std::string stage2_checkpoint = "models/synth_stage2.pth.tar";  // demo's model_path
  std::string save_prefix = "runs/synth/stage";                   // save_path = <prefix>1 / <prefix>2
  bool test_paths = false;  // TEST model_path/save_folder = <save_path>/model/model.pth.tar, <save_path>/result
  // The configs synth-data writes into the dataset folder: every path inside it (the data
  // itself, wav2vec2/ written beside it, runs/stage1 and runs/stage2 for the trained models),
  // so `train --config DATA/stage1.yaml`, then stage2.yaml, works from any working directory.
  void dataset_folder_paths();
  std::vector<std::string> train_subjects, val_subjects, test_subjects;
  int64_t vertex_dim = 0;      // V*3
  int64_t train_sequences = 0; // #train subjects x sentences
};
std::string config_yaml(int stage, const ConfigParams& p);  // stage 1 or 2
std::string demo_yaml(const ConfigParams& p);
ConfigParams config_params(const SynthOptions& o);  // for the default face, no files written
// Writes stage1.yaml, stage2.yaml and demo.yaml for `o` (data_root = o.out) into `dir`
// (how config/synth/*.yaml are made: `codetalker synth-data --write-configs config/synth`).
void write_configs(const SynthOptions& o, const std::string& dir);

// config/synth/wav2vec2/config.json: the tiny speech-encoder architecture of the synthetic
// model, also written into each dataset folder (wav2vec2/config.json).
const std::string& wav2vec2_config_json();

// Times each phase for `n` sequences of one subject (nothing written) and
// returns a small table.
std::string bench_synth(int n, uint64_t seed = 1);

}  // namespace codetalker::data::synth
