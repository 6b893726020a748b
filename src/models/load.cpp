// Models from released-style configs and checkpoints (moved out of train/: inference,
// the C API and the Python module load models without the training code).
#include "codetalker/models/load.h"

#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
#include <future>

#include "codetalker/io/error.h"
#include "codetalker/nn/skip_init.h"
#include "codetalker/models/state_dict.h"

namespace fs = std::filesystem;

namespace codetalker {

void register_extra_keys(io::Config& cfg) {
  // Keys codetalker adds to the released layout (absent from the original YAMLs).
  cfg.declare("max_steps", io::ConfigType::Int, io::ConfigValue::of_int(0));             // stop after N optimizer steps
  // Micro-batches (samples) accumulated per optimizer step on each rank (sampler.h).
  cfg.declare("grad_accum", io::ConfigType::Int, io::ConfigValue::of_int(1), "TRAIN");
  cfg.declare("dropout", io::ConfigType::Float, io::ConfigValue::none());                // override every dropout p
  cfg.declare("instance_norm", io::ConfigType::Bool, io::ConfigValue::of_bool(true));    // false: Table 2 "w/o IN"
  // Stage-II decoder: regression (CodeTalker) or ce (Table 3's cross-entropy variant), and its CE weight.
  cfg.declare("decoder", io::ConfigType::String, io::ConfigValue::of_string("regression"), "PREDICTOR");
  cfg.declare("ce_weight", io::ConfigType::Float, io::ConfigValue::of_float(1.0), "LOSS");
  // Declared so that integer overrides (`reg_weight 0`, Table 3's variants) are accepted as floats.
  cfg.declare("reg_weight", io::ConfigType::Float, io::ConfigValue::of_float(1.0), "LOSS");
  cfg.declare("motion_weight", io::ConfigType::Float, io::ConfigValue::of_float(1.0), "LOSS");
  // Stage II (regression decoder): probability that a teacher-forced previous frame is the model's
  // own free-running frame instead (scheduled sampling; 0 = the released teacher forcing).
  cfg.declare("scheduled_sampling", io::ConfigType::Float, io::ConfigValue::of_float(0.0), "TRAIN");
}

VQConfig vq_config_from(const io::Config& cfg) {
  VQConfig c;
  const std::string arch = cfg.get_string("arch", "stage1_vocaset");
  const std::string dataset = cfg.get_string("dataset", "vocaset");
  c.variant = (arch.find("BIWI") != std::string::npos || dataset == "BIWI") ? Variant::BIWI : Variant::Vocaset;
  c.in_dim = cfg.get_int("in_dim");
  c.hidden_size = cfg.get_int("hidden_size");
  c.num_hidden_layers = cfg.get_int("num_hidden_layers");
  c.num_attention_heads = cfg.get_int("num_attention_heads");
  c.intermediate_size = cfg.get_int("intermediate_size");
  c.quant_factor = cfg.get_int("quant_factor", 0);
  c.face_quan_num = cfg.get_int("face_quan_num");
  c.neg = cfg.get_double("neg", 0.2);
  c.in_affine = cfg.get_bool("INaffine", false);
  c.instance_norm = cfg.get_bool("instance_norm", true);
  c.n_embed = cfg.get_int("n_embed");
  c.zquant_dim = cfg.get_int("zquant_dim");
  if (cfg.has("dropout") && !cfg.is_null("dropout")) c.dropout = cfg.get_double("dropout");
  return c;
}

namespace {

// Strict loads of arrays read for this one module: they lend it their buffers.
LoadOptions sharing_load() {
  LoadOptions o;
  o.share_buffers = true;
  return o;
}

// A model every key of which a strict load fills: built without the random initialisation.
template <typename M, typename C>
M construct_for_load(const C& c) {
  SkipRandomInit skip;
  return M(c);
}

// Builds a model whose sizes come from the config `source`: running out of memory names the
// config (its sizes are what asked for the memory) instead of surfacing as a bare allocator error.
template <typename Build>
auto building_from(const std::string& source, Build&& build) -> decltype(build()) {
  try {
    return build();
  } catch (const std::bad_alloc&) {
    throw FormatError(source, "out of memory building the model its sizes describe");
  } catch (const c10::Error& e) {
    const std::string what = e.what_without_backtrace();
    if (what.find("allocate") == std::string::npos) throw;
    throw FormatError(source, "out of memory building the model its sizes describe (" + what + ")");
  }
}

}  // namespace

VQAutoEncoder load_vq_autoencoder(const VQConfig& c, const std::string& checkpoint) {
  VQAutoEncoder m = construct_for_load<VQAutoEncoder>(c);
  load_state_dict(*m, read_state_dict_file(checkpoint), checkpoint, sharing_load());
  return m;
}

CodeTalkerConfig codetalker_config_from(const io::Config& cfg, const std::string& wav2vec2_dir) {
  CodeTalkerConfig c;
  c.vq = vq_config_from(cfg);
  c.dataset = cfg.get_string("dataset") == "BIWI" ? Variant::BIWI : Variant::Vocaset;
  c.vq.variant = c.dataset;
  c.feature_dim = cfg.get_int("feature_dim");
  c.vertice_dim = cfg.get_int("vertice_dim");
  c.period = cfg.get_int("period");
  c.num_layers = cfg.get_int("num_layers");
  c.n_head = cfg.get_int("n_head", 4);
  c.n_subjects = static_cast<int64_t>(cfg.get_string_list("train_subjects").size());
  if (c.n_subjects == 0) throw FormatError(cfg.source(), "train_subjects is empty");
  const std::string json = wav2vec2_dir.empty() ? std::string() : wav2vec2_dir + "/config.json";
  if (!json.empty() && fs::exists(json)) c.wav2vec2 = Wav2Vec2Config::from_json_file(json);
  if (cfg.has("dropout") && !cfg.is_null("dropout")) {
    const double p = cfg.get_double("dropout");
    c.dropout = p;
    c.vq.dropout = p;
    c.wav2vec2.set_all_dropout(p);
  }
  return c;
}

int64_t condition_index(const io::Config& cfg, const std::string& subject) {
  const auto subjects = cfg.get_string_list("train_subjects");
  for (size_t i = 0; i < subjects.size(); ++i)
    if (subjects[i] == subject) return static_cast<int64_t>(i);
  std::string list;
  for (const auto& s : subjects) list += (list.empty() ? "" : ", ") + s;
  throw Error("unknown condition subject '" + subject + "': the model was trained on " + list);
}

StageIIDecoder stage2_decoder(const io::Config& cfg) {
  const std::string d = cfg.get_string("decoder", "regression");
  if (d == "regression") return StageIIDecoder::Regression;
  if (d == "ce") return StageIIDecoder::CE;
  throw FormatError(cfg.source(), "unknown decoder '" + d + "' (valid: regression, ce)");
}

const char* decoder_name(StageIIDecoder d) { return d == StageIIDecoder::CE ? "ce" : "regression"; }

CEWeights ce_weights_from(const io::Config& cfg) {
  CEWeights w;
  w.ce = cfg.get_double("ce_weight", 1.0);
  w.reg = cfg.get_double("reg_weight", 1.0);
  w.motion = cfg.get_double("motion_weight", 1.0);
  if (w.ce == 0 && w.reg == 0 && w.motion == 0)
    throw FormatError(cfg.source(), "decoder ce: ce_weight, reg_weight and motion_weight are all 0");
  return w;
}

namespace {

struct ResolvedPaths {
  std::string w2v, vq;
};

ResolvedPaths resolve_stage2_paths(const io::Config& cfg, const StageIIPaths& paths) {
  ResolvedPaths r;
  // Config paths arrive absolute (io::Config's rule); a flag's is relative to the working directory.
  r.w2v = !paths.wav2vec2.empty() ? paths.wav2vec2 : cfg.get_string("wav2vec2model_path", "");
  // A folder the caller names must be one (the config's default may be absent: the built-in
  // base-960h architecture is used then, as documented).
  if (!paths.wav2vec2.empty() && !fs::exists(fs::path(r.w2v) / "config.json"))
    throw FormatError(paths.wav2vec2, fs::is_directory(r.w2v) ? "not a Hugging Face wav2vec2 folder (no config.json)"
                                                               : "wav2vec2 folder not found");
  r.vq = !paths.vqvae.empty() ? paths.vqvae : cfg.get_string("vqvae_pretrained_path", "");
  if (r.vq.empty() || !fs::exists(r.vq))
    throw FormatError(cfg.source(), "stage-I checkpoint not found: '" + r.vq + "' (vqvae_pretrained_path or --vqvae)");
  return r;
}

// The checkpoints, mapped, CRC-checked and parsed on threads of their own while the model is
// constructed (VOCASET: stage I ~0.3 s, stage II ~0.4 s, construction ~0.25 s, each on one core).
struct Stage2Files {
  std::future<NamedArrays> vq, stage2;
};

Stage2Files start_reading(const ResolvedPaths& r, const StageIIPaths& paths) {
  Stage2Files f;
  f.vq = std::async(std::launch::async, [p = r.vq] { return read_state_dict_file(p); });
  if (!paths.stage2.empty())
    f.stage2 = std::async(std::launch::async, [p = paths.stage2] { return read_state_dict_file(p); });
  return f;
}

// Either decoder: the stage-I weights into `autoencoder.*`, then the stage-II checkpoint
// (without autoencoder.*) or the wav2vec2 folder's weights.
void load_stage2_weights(torch::nn::Module& model, VQAutoEncoder& autoencoder, Wav2Vec2Model& audio_encoder,
                         const io::Config& cfg, const ResolvedPaths& r, const StageIIPaths& paths, Stage2Files& files) {
  const std::string& w2v = r.w2v;
  load_state_dict(*autoencoder, files.vq.get(), r.vq, sharing_load());
  if (!paths.stage2.empty()) {
    // The released save omits autoencoder.*: every other key must be there.
    NamedArrays arrays;
    NamedArrays audio;
    for (auto& kv : files.stage2.get()) {
      if (kv.first.rfind("autoencoder.", 0) == 0) continue;
      if (kv.first.rfind("audio_encoder.", 0) == 0) audio.emplace_back(kv.first.substr(14), kv.second);
      else arrays.emplace_back(kv.first, kv.second);
    }
    for (auto& kv : canonical_wav2vec2_keys(audio)) arrays.emplace_back("audio_encoder." + kv.first, kv.second);
    LoadOptions opts = sharing_load();
    opts.ignore_prefixes = {"autoencoder."};
    try {
      load_state_dict(model, arrays, paths.stage2, opts);
    } catch (const FormatError& e) {
      const std::string what = e.what();
      if (what.find("missing key") != std::string::npos || what.find("unexpected key") != std::string::npos)
        throw FormatError("", what + "; the config selects decoder " + decoder_name(stage2_decoder(cfg)) +
                                  ": was the checkpoint trained with the other decoder (key `decoder` in " +
                                  cfg.source() + ")?");
      // The speech encoder's shape comes from the wav2vec2 folder's config.json; without one the
      // built-in base-960h architecture stands in, which a smaller encoder's checkpoint does not fit.
      if (what.find("'audio_encoder.") != std::string::npos && !fs::exists(fs::path(w2v) / "config.json"))
        throw FormatError("", what + "; no wav2vec2 folder was found at '" + w2v + "' (wav2vec2model_path in " +
                                  cfg.source() + ", or --wav2vec2), so the built-in wav2vec2-base-960h "
                                  "architecture was assumed: name the folder the checkpoint was trained with");
      throw;
    }
  } else {
    if (!fs::is_directory(w2v))
      throw FormatError(cfg.source(), "wav2vec2 folder not found: '" + w2v + "' (wav2vec2model_path or --wav2vec2)");
    if (fs::exists(fs::path(w2v) / "model.safetensors") || fs::exists(fs::path(w2v) / "pytorch_model.bin"))
      load_wav2vec2_weights(audio_encoder, read_hf_weights(w2v), w2v);
    else  // an architecture-only folder (e.g. config/synth/wav2vec2): train the speech encoder from scratch
      std::fprintf(stderr, "note: %s has no weights: the wav2vec2 encoder starts from random initialisation\n",
                   w2v.c_str());
  }
}

}  // namespace

CodeTalker load_codetalker(const io::Config& cfg, const StageIIPaths& paths) {
  if (stage2_decoder(cfg) != StageIIDecoder::Regression)
    throw FormatError(cfg.source(), "decoder ce is not supported here, only decoder regression (train, test and "
                                    "predict support decoder ce; library: load_codetalker_ce)");
  const ResolvedPaths r = resolve_stage2_paths(cfg, paths);
  const CodeTalkerConfig c = codetalker_config_from(cfg, fs::is_directory(r.w2v) ? r.w2v : std::string());
  // With a stage-II checkpoint every key is loaded (strictly): no random initialisation to
  // overwrite. Without one (training from the wav2vec2 weights) the decoder starts random.
  Stage2Files files = start_reading(r, paths);
  CodeTalker m = building_from(cfg.source(), [&] { return paths.stage2.empty() ? CodeTalker(c) : construct_for_load<CodeTalker>(c); });
  load_stage2_weights(*m, m->autoencoder, m->audio_encoder, cfg, r, paths, files);
  return m;
}

CodeTalkerCE load_codetalker_ce(const io::Config& cfg, const StageIIPaths& paths) {
  if (stage2_decoder(cfg) != StageIIDecoder::CE)
    throw FormatError(cfg.source(), "this config selects decoder regression: use load_codetalker");
  const ResolvedPaths r = resolve_stage2_paths(cfg, paths);
  const CodeTalkerConfig c = codetalker_config_from(cfg, fs::is_directory(r.w2v) ? r.w2v : std::string());
  // With a stage-II checkpoint every key is loaded (strictly): no random initialisation to
  // overwrite. Without one (training from the wav2vec2 weights) the decoder starts random.
  Stage2Files files = start_reading(r, paths);
  CodeTalkerCE m = building_from(cfg.source(), [&] { return paths.stage2.empty() ? CodeTalkerCE(c) : construct_for_load<CodeTalkerCE>(c); });
  load_stage2_weights(*m, m->autoencoder, m->audio_encoder, cfg, r, paths, files);
  return m;
}
}  // namespace codetalker
