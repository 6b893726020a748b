// The C API (codetalker_c.h): a thin layer over the C++ API of codetalker.h. Every entry
// point catches everything (guarded, capi_support.h) and turns it into a status and a
// thread-local message. Retargets and rigs: characters_c.cpp.
#include "codetalker/codetalker_c.h"

#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include "capi_support.h"
#include "codetalker/codetalker.h"

struct ct_model {
  explicit ct_model(codetalker::Animator a) : animator(std::move(a)) {
    for (const std::string& c : animator.conditions()) names.push_back(c.c_str());
    names.push_back(nullptr);
  }
  codetalker::Animator animator;
  std::vector<const char*> names;  // animator.conditions(), NULL-terminated
};

struct ct_stream {
  explicit ct_stream(codetalker::Stream s) : stream(std::move(s)) {}
  codetalker::Stream stream;
  std::vector<float> frames;  // what the last push/finish returned (the caller's view)
  bool finished = false;
};

namespace {

using namespace codetalker::capi;

codetalker::EngineMode engine_mode(ct_mode m, const char* fn) {
  const char* name = ct_mode_name(m);
  if (!name) throw_status(CT_ERROR_INVALID_ARGUMENT, std::string(fn) + ": mode " + std::to_string(int(m)) +
                                                         " is not a ct_mode (CT_MODE_EXACT ... CT_MODE_REFERENCE)");
  return codetalker::parse_engine_mode(name);
}

codetalker::StyleChoice style_of(const ct_style* s, const char* fn) {
  need(s, fn, "style");
  need(s->condition, fn, "style->condition");
  return {s->condition, str(s->condition2), s->weight};
}

void set_frames(ct_stream* s, std::vector<float> frames, const float** out, int64_t* n) {
  s->frames = std::move(frames);
  *out = s->frames.empty() ? nullptr : s->frames.data();
  *n = static_cast<int64_t>(s->frames.size()) / s->stream.vertex_dim();
}

}  // namespace

extern "C" {

const char* ct_last_error(void) { return t_error.c_str(); }

const char* ct_status_name(ct_status status) {
  switch (status) {
    case CT_OK: return "CT_OK";
    case CT_ERROR_INVALID_ARGUMENT: return "CT_ERROR_INVALID_ARGUMENT";
    case CT_ERROR_FILE: return "CT_ERROR_FILE";
    case CT_ERROR_FORMAT: return "CT_ERROR_FORMAT";
    case CT_ERROR_STATE: return "CT_ERROR_STATE";
    case CT_CANCELLED: return "CT_CANCELLED";
    case CT_ERROR_OUT_OF_MEMORY: return "CT_ERROR_OUT_OF_MEMORY";
    case CT_ERROR_INTERNAL: return "CT_ERROR_INTERNAL";
  }
  return "unknown status";
}

const char* ct_version(void) { return codetalker::version(); }

void ct_free(void* buffer) { std::free(buffer); }

const char* ct_mode_name(ct_mode mode) {
  switch (mode) {
    case CT_MODE_EXACT: return codetalker::engine_mode_name(codetalker::EngineMode::Exact);
    case CT_MODE_WINDOW: return codetalker::engine_mode_name(codetalker::EngineMode::Window);
    case CT_MODE_CACHED: return codetalker::engine_mode_name(codetalker::EngineMode::Cached);
    case CT_MODE_REFERENCE: return codetalker::engine_mode_name(codetalker::EngineMode::Reference);
  }
  return nullptr;
}

ct_status ct_mode_parse(const char* name, ct_mode* mode) {
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    need(name, "ct_mode_parse", "name");
    need(mode, "ct_mode_parse", "mode");
    const codetalker::EngineMode m = codetalker::parse_engine_mode(name);
    for (ct_mode c : {CT_MODE_EXACT, CT_MODE_WINDOW, CT_MODE_CACHED, CT_MODE_REFERENCE})
      if (engine_mode(c, "ct_mode_parse") == m) *mode = c;
  });
}

// ---------------------------------------------------------------- model

void ct_model_options_init(ct_model_options* o) {
  if (!o) return;
  const codetalker::AnimatorOptions d;
  *o = ct_model_options{};
  o->mode = CT_MODE_EXACT;
  o->window = d.window;
  o->threads = d.threads;
  o->temperature = d.temperature;
  o->top_p = d.top_p;
  o->seed = d.seed;
}

ct_status ct_model_create(const ct_model_options* o, ct_model** model) {
  if (model) *model = nullptr;
  return guarded(CT_ERROR_FORMAT, [&] {
    const char* fn = "ct_model_create";
    need(o, fn, "options");
    need(model, fn, "model");
    need(o->config, fn, "options->config");
    need(o->checkpoint, fn, "options->checkpoint");
    codetalker::AnimatorOptions ao;
    ao.config = o->config;
    ao.checkpoint = o->checkpoint;
    ao.vqvae = str(o->vqvae);
    ao.wav2vec2 = str(o->wav2vec2);
    ao.mode = engine_mode(o->mode, fn);
    ao.window = o->window;
    if (ao.mode != codetalker::EngineMode::Exact && ao.mode != codetalker::EngineMode::Reference && o->window < 1)
      throw_status(CT_ERROR_INVALID_ARGUMENT, std::string(fn) + ": window " + std::to_string(o->window) +
                                                  " (the window and cached modes need at least 1 frame)");
    if (o->threads < 0)
      throw_status(CT_ERROR_INVALID_ARGUMENT, std::string(fn) + ": threads " + std::to_string(o->threads) +
                                                  " (0 keeps the process setting, > 0 sets it)");
    ao.threads = o->threads;
    ao.temperature = o->temperature;
    ao.top_p = o->top_p;
    ao.seed = o->seed;
    if (o->n_overrides % 2 != 0)
      throw_status(CT_ERROR_INVALID_ARGUMENT, std::string(fn) + ": " + std::to_string(o->n_overrides) +
                                                  " overrides: they come in KEY VALUE pairs");
    if (o->n_overrides) need(o->overrides, fn, "options->overrides");
    for (size_t i = 0; i < o->n_overrides; ++i) {
      need(o->overrides[i], fn, "an override");
      ao.overrides.emplace_back(o->overrides[i]);
    }
    // The C++ API falls back to the built-in wav2vec2 architecture for a folder without
    // config.json, which for a mistyped folder ends in a puzzling shape mismatch: say so here.
    if (!ao.wav2vec2.empty() && ::access(ao.wav2vec2.c_str(), R_OK) != 0)
      throw_status(CT_ERROR_FILE, ao.wav2vec2 + ": wav2vec2 folder cannot be opened: " + std::strerror(errno));
    // The C++ API names any other file it cannot read; a missing one is CT_ERROR_FILE (guarded).
    *model = new ct_model(codetalker::Animator(ao));
  });
}

void ct_model_destroy(ct_model* model) { delete model; }

size_t ct_model_condition_count(const ct_model* m) {
  return have(m, "ct_model_condition_count") ? m->animator.conditions().size() : 0;
}
const char* const* ct_model_conditions(const ct_model* m) {
  return have(m, "ct_model_conditions") ? m->names.data() : nullptr;
}
double ct_model_fps(const ct_model* m) { return have(m, "ct_model_fps") ? m->animator.fps() : 0; }
int64_t ct_model_vertex_dim(const ct_model* m) { return have(m, "ct_model_vertex_dim") ? m->animator.vertex_dim() : 0; }
int64_t ct_model_min_samples(const ct_model* m) {
  int64_t n = 0;
  if (have(m, "ct_model_min_samples") &&
      guarded(CT_ERROR_INTERNAL, [&] { n = m->animator.min_samples(); }) != CT_OK)
    return 0;
  return n;
}
const char* ct_model_dataset(const ct_model* m) {
  return have(m, "ct_model_dataset") ? m->animator.dataset().c_str() : nullptr;
}

// ---------------------------------------------------------------- offline

ct_status ct_animate(const ct_model* model, const float* speech, size_t n, const float* tmpl, size_t tmpl_n,
                     const ct_style* style, ct_progress_fn progress, void* user, ct_animation* out) {
  if (out) *out = ct_animation{};
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_animate";
    need(model, fn, "model");
    need(speech, fn, "speech");
    need(tmpl, fn, "template");
    need(out, fn, "out");
    codetalker::ProgressFn on_frame;
    if (progress) on_frame = [progress, user](int64_t done, int64_t total) { return progress(done, total, user) != 0; };
    codetalker::Animation a = model->animator.animate(speech, n, tmpl, tmpl_n, style_of(style, fn), on_frame);
    out->vertices = malloc_copy(a.vertices);
    out->frames = a.frames;
    out->vertex_dim = a.vertex_dim;
    out->fps = a.fps;
  });
}

void ct_animation_free(ct_animation* a) {
  if (!a) return;
  std::free(a->vertices);
  *a = ct_animation{};
}

// ---------------------------------------------------------------- streaming

void ct_stream_options_init(ct_stream_options* o) {
  if (!o) return;
  const codetalker::StreamSettings d;
  o->window = d.window;
  o->chunk_s = d.chunk_s;
  o->lookahead_s = d.lookahead_s;
  o->context_s = d.context_s;
  o->mode = d.mode == codetalker::EngineMode::Window ? CT_MODE_WINDOW : CT_MODE_CACHED;
}

ct_status ct_stream_create(const ct_model* model, const float* tmpl, size_t tmpl_n, const ct_style* style,
                           const ct_stream_options* options, ct_stream** stream) {
  if (stream) *stream = nullptr;
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_stream_create";
    need(model, fn, "model");
    need(tmpl, fn, "template");
    need(stream, fn, "stream");
    codetalker::StreamSettings settings;
    if (options) {
      settings.window = options->window;
      settings.chunk_s = options->chunk_s;
      settings.lookahead_s = options->lookahead_s;
      settings.context_s = options->context_s;
      settings.mode = engine_mode(options->mode, fn);
    }
    *stream = new ct_stream(model->animator.stream(tmpl, tmpl_n, style_of(style, fn), settings));
  });
}

ct_status ct_stream_push(ct_stream* s, const float* samples, size_t n, const float** frames, int64_t* n_frames) {
  if (frames) *frames = nullptr;
  if (n_frames) *n_frames = 0;
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_stream_push";
    need(s, fn, "stream");
    need(frames, fn, "frames");
    need(n_frames, fn, "n_frames");
    if (n) need(samples, fn, "samples");
    if (s->finished) throw_status(CT_ERROR_STATE, std::string(fn) + ": the stream is finished (push after ct_stream_finish)");
    set_frames(s, n ? s->stream.push(samples, n) : std::vector<float>{}, frames, n_frames);
  });
}

ct_status ct_stream_finish(ct_stream* s, const float** frames, int64_t* n_frames) {
  if (frames) *frames = nullptr;
  if (n_frames) *n_frames = 0;
  return guarded(CT_ERROR_INVALID_ARGUMENT, [&] {
    const char* fn = "ct_stream_finish";
    need(s, fn, "stream");
    need(frames, fn, "frames");
    need(n_frames, fn, "n_frames");
    s->finished = true;
    set_frames(s, s->stream.finish(), frames, n_frames);
  });
}

void ct_stream_destroy(ct_stream* s) { delete s; }

double ct_stream_latency(const ct_stream* s) { return have(s, "ct_stream_latency") ? s->stream.latency_s() : 0; }
int64_t ct_stream_frames_emitted(const ct_stream* s) {
  return have(s, "ct_stream_frames_emitted") ? s->stream.frames_emitted() : 0;
}
int64_t ct_stream_vertex_dim(const ct_stream* s) { return have(s, "ct_stream_vertex_dim") ? s->stream.vertex_dim() : 0; }
double ct_stream_fps(const ct_stream* s) { return have(s, "ct_stream_fps") ? s->stream.fps() : 0; }

// ---------------------------------------------------------------- files

ct_status ct_load_audio(const char* path, float** samples, size_t* n) {
  if (samples) *samples = nullptr;
  if (n) *n = 0;
  return guarded(CT_ERROR_FORMAT, [&] {
    need(path, "ct_load_audio", "path");
    need(samples, "ct_load_audio", "samples");
    need(n, "ct_load_audio", "n_samples");
    const std::vector<float> pcm = codetalker::load_audio(path);
    *samples = malloc_copy(pcm);
    *n = pcm.size();
  });
}

ct_status ct_load_face(const char* path, const char* subject, ct_face* face) {
  if (face) *face = ct_face{};
  return guarded(CT_ERROR_FORMAT, [&] {
    need(path, "ct_load_face", "path");
    need(face, "ct_load_face", "face");
    const codetalker::Face f = codetalker::load_face(path, str(subject));
    *face = face_of(f.vertices, f.faces);
  });
}

void ct_face_free(ct_face* face) {
  if (!face) return;
  std::free(face->vertices);
  std::free(face->triangles);
  *face = ct_face{};
}

}  // extern "C"
