/* Every error path of the C API (compiled as C99): a non-zero status, the documented one,
 * and a ct_last_error() message naming the problem; outputs left empty; a successful call
 * after failures still works; messages are per thread.
 *
 *   test_capi_errors SHARED_DIR WORK_DIR SOURCE_DIR
 *
 * $CODETALKER_SHARED overrides SHARED_DIR. Without ../shared/golden the checks that need a
 * model are skipped (exit 77), or fail when CODETALKER_REQUIRE_GOLDEN=1. */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "codetalker/codetalker_c.h"

static int failures = 0;

#define PATH_CAP 4096
/* out = a + b (out has PATH_CAP bytes); exits on a path too long. */
static char* join(char* out, const char* a, const char* b) {
  const size_t la = strlen(a), lb = strlen(b);
  if (la + lb + 1 > PATH_CAP) {
    fprintf(stderr, "path too long: %s%s\n", a, b);
    exit(1);
  }
  memcpy(out, a, la);
  memcpy(out + la, b, lb + 1);
  return out;
}

#define CHECK(cond)                                                            \
  do {                                                                         \
    if (!(cond)) {                                                             \
      fprintf(stderr, "%s:%d: FAILED: %s\n", __FILE__, __LINE__, #cond);       \
      ++failures;                                                              \
    }                                                                          \
  } while (0)

/* status == want, and the message contains each of the NULL-terminated words. */
static void expect_error_(const char* what, int line, ct_status got, ct_status want, const char* const* words) {
  const char* msg = ct_last_error();
  size_t i;
  if (got != want) {
    fprintf(stderr, "line %d: %s: status %s, expected %s (message: %s)\n", line, what, ct_status_name(got),
            ct_status_name(want), msg);
    ++failures;
  }
  if (msg == NULL || msg[0] == '\0') {
    fprintf(stderr, "line %d: %s: empty ct_last_error()\n", line, what);
    ++failures;
    return;
  }
  for (i = 0; words[i]; ++i)
    if (!strstr(msg, words[i])) {
      fprintf(stderr, "line %d: %s: message \"%s\" lacks \"%s\"\n", line, what, msg, words[i]);
      ++failures;
    }
  printf("ok   %-44s %s: %s\n", what, ct_status_name(got), msg);
}
#define EXPECT_ERROR(what, call, want, ...)                                \
  do {                                                                     \
    const char* const words_[] = {__VA_ARGS__, NULL};                      \
    expect_error_(what, __LINE__, (call), (want), words_);                 \
  } while (0)

static void write_text(const char* path, const char* text) {
  FILE* f = fopen(path, "wb");
  if (!f || fputs(text, f) < 0) {
    fprintf(stderr, "cannot write %s\n", path);
    exit(1);
  }
  fclose(f);
}

/* The first `bytes` bytes of `from` into `to`: a WAV cut short, its header promising more. */
static void copy_prefix(const char* from, const char* to, size_t bytes) {
  char buf[4096];
  FILE* in = fopen(from, "rb");
  FILE* out = fopen(to, "wb");
  size_t got;
  if (!in || !out || bytes > sizeof buf || (got = fread(buf, 1, bytes, in)) != bytes || fwrite(buf, 1, got, out) != got) {
    fprintf(stderr, "cannot copy %s to %s\n", from, to);
    exit(1);
  }
  fclose(in);
  fclose(out);
}

static int stop_at_3(int64_t done, int64_t total, void* user) {
  (void)total;
  ++*(int*)user;
  return done < 3;
}

static const char* other_thread_message;
static void* fail_in_other_thread(void* arg) {
  float* p = NULL;
  size_t n = 0;
  (void)arg;
  ct_load_audio("/no/such/other-thread.wav", &p, &n);
  other_thread_message = strstr(ct_last_error(), "other-thread.wav") ? "seen" : "missing";
  return NULL;
}

/* Reads a float32 .npy written by numpy (header length at bytes 8-9, version 1). */
static float* read_f32_npy(const char* path, size_t* n) {
  FILE* f = fopen(path, "rb");
  unsigned char h[10];
  long size;
  float* out;
  size_t hlen;
  if (!f || fread(h, 1, 10, f) != 10 || h[6] != 1) {
    fprintf(stderr, "cannot read %s\n", path);
    exit(1);
  }
  hlen = (size_t)h[8] | (size_t)h[9] << 8;
  fseek(f, 0, SEEK_END);
  size = ftell(f);
  *n = ((size_t)size - 10 - hlen) / sizeof(float);
  out = malloc(*n * sizeof(float));
  fseek(f, (long)(10 + hlen), SEEK_SET);
  if (!out || fread(out, sizeof(float), *n, f) != *n) {
    fprintf(stderr, "cannot read %s\n", path);
    exit(1);
  }
  fclose(f);
  return out;
}

int main(int argc, char** argv) {
  char work[PATH_CAP], path[PATH_CAP], golden[PATH_CAP], ck[PATH_CAP], cfg[PATH_CAP], stage2[PATH_CAP], stage1[PATH_CAP],
      w2v[PATH_CAP], wav[PATH_CAP], tmpl_path[PATH_CAP];
  const char* shared = getenv("CODETALKER_SHARED");
  const char* req = getenv("CODETALKER_REQUIRE_GOLDEN");
  const int required = req && req[0] && strcmp(req, "0") != 0;
  ct_model_options o;
  ct_model* m = (ct_model*)1;
  ct_mode mode;
  ct_face face;
  ct_animation anim;
  ct_style style;
  ct_stream* s = (ct_stream*)1;
  const float* frames = (const float*)1;
  int64_t nf = -1;
  float* pcm = (float*)1;
  size_t n_pcm = 7;
  float* speech;
  size_t n_speech;
  float* tmpl;
  size_t n_tmpl;
  int calls = 0;
  pthread_t th;
  struct stat st;

  if (argc != 4) {
    fprintf(stderr, "usage: %s SHARED_DIR WORK_DIR SOURCE_DIR\n", argv[0]);
    return 2;
  }
  if (!shared || !shared[0]) shared = argv[1];
  snprintf(work, sizeof work, "%s/capi-errors-%ld", argv[2], (long)getpid());
  mkdir(argv[2], 0777);
  if (mkdir(work, 0777) != 0) {
    fprintf(stderr, "cannot create %s\n", work);
    return 1;
  }

  /* ---- without a model ---- */
  CHECK(ct_last_error() != NULL && ct_last_error()[0] == '\0'); /* no failure yet in this thread */
  CHECK(strcmp(ct_status_name(CT_OK), "CT_OK") == 0);
  CHECK(ct_version()[0] != '\0');
  EXPECT_ERROR("model: NULL options", ct_model_create(NULL, &m), CT_ERROR_INVALID_ARGUMENT, "options");
  CHECK(m == NULL); /* outputs are reset even on failure */
  EXPECT_ERROR("model: NULL out", ct_model_create(&o, NULL), CT_ERROR_INVALID_ARGUMENT, "model");
  ct_model_options_init(&o);
  EXPECT_ERROR("model: no config", ct_model_create(&o, &m), CT_ERROR_INVALID_ARGUMENT, "options->config");
  join(path, work, "/no-such-config.yaml");
  o.config = path;
  o.checkpoint = path;
  EXPECT_ERROR("model: missing config", ct_model_create(&o, &m), CT_ERROR_FILE, "no-such-config.yaml");
  join(path, work, "/bad.yaml");
  write_text(path, "DATA: [unclosed\n  : :\n");
  EXPECT_ERROR("model: malformed config", ct_model_create(&o, &m), CT_ERROR_FORMAT, "bad.yaml");
  o.mode = (ct_mode)42;
  EXPECT_ERROR("model: bad mode", ct_model_create(&o, &m), CT_ERROR_INVALID_ARGUMENT, "mode 42");
  o.mode = CT_MODE_CACHED;
  o.window = 0;
  EXPECT_ERROR("model: window 0", ct_model_create(&o, &m), CT_ERROR_INVALID_ARGUMENT, "window 0");
  o.window = 32;
  o.threads = -1;
  EXPECT_ERROR("model: threads -1", ct_model_create(&o, &m), CT_ERROR_INVALID_ARGUMENT, "threads -1");
  CHECK(m == NULL);
  ct_model_options_init(&o);
  EXPECT_ERROR("mode: unknown name", ct_mode_parse("fast", &mode), CT_ERROR_INVALID_ARGUMENT, "'fast'", "exact", "cached");
  CHECK(ct_mode_parse("window", &mode) == CT_OK && mode == CT_MODE_WINDOW);
  CHECK(strcmp(ct_mode_name(CT_MODE_REFERENCE), "reference") == 0 && ct_mode_name((ct_mode)9) == NULL);

  EXPECT_ERROR("audio: NULL path", ct_load_audio(NULL, &pcm, &n_pcm), CT_ERROR_INVALID_ARGUMENT, "path");
  CHECK(pcm == NULL && n_pcm == 0);
  join(path, work, "/missing.wav");
  EXPECT_ERROR("audio: missing file", ct_load_audio(path, &pcm, &n_pcm), CT_ERROR_FILE, "missing.wav");
  join(path, work, "/noise.wav");
  write_text(path, "this is not audio at all, just some text that no decoder takes");
  EXPECT_ERROR("audio: not audio", ct_load_audio(path, &pcm, &n_pcm), CT_ERROR_FORMAT, "noise.wav");
  memset(&face, 0xff, sizeof face);
  EXPECT_ERROR("face: NULL path", ct_load_face(NULL, NULL, &face), CT_ERROR_INVALID_ARGUMENT, "path");
  CHECK(face.vertices == NULL && face.vertices_len == 0 && face.triangles == NULL);
  join(path, work, "/missing.ply");
  EXPECT_ERROR("face: missing file", ct_load_face(path, NULL, &face), CT_ERROR_FILE, "missing.ply");
  join(path, work, "/bad.npy");
  write_text(path, "\x93NUMPY but not really");
  EXPECT_ERROR("face: malformed npy", ct_load_face(path, NULL, &face), CT_ERROR_FORMAT, "bad.npy");
  join(path, argv[3], "/models/synth_face.ply");
  EXPECT_ERROR("face: subject for a mesh", ct_load_face(path, "M1", &face), CT_ERROR_FORMAT, "subject");
  CHECK(ct_load_face(path, NULL, &face) == CT_OK && face.vertices_len > 0 && face.triangles_len > 0);
  ct_face_free(&face);
  CHECK(face.vertices == NULL);
  ct_face_free(NULL);
  ct_animation_free(NULL);
  ct_free(NULL);

  EXPECT_ERROR("accessor: NULL model", (ct_model_fps(NULL) == 0 ? CT_ERROR_INVALID_ARGUMENT : CT_OK),
               CT_ERROR_INVALID_ARGUMENT, "ct_model_fps", "NULL");
  CHECK(ct_model_conditions(NULL) == NULL && ct_model_condition_count(NULL) == 0);
  EXPECT_ERROR("push: NULL stream", ct_stream_push(NULL, NULL, 0, &frames, &nf), CT_ERROR_INVALID_ARGUMENT, "stream");
  CHECK(frames == NULL && nf == 0);
  EXPECT_ERROR("animate: NULL model", ct_animate(NULL, NULL, 0, NULL, 0, NULL, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "model");
  CHECK(anim.vertices == NULL && anim.frames == 0);

  /* Messages are per thread: a failure elsewhere leaves this thread's message. */
  ct_load_audio("/no/such/this-thread.wav", &pcm, &n_pcm);
  CHECK(pthread_create(&th, NULL, fail_in_other_thread, NULL) == 0 && pthread_join(th, NULL) == 0);
  CHECK(other_thread_message && strcmp(other_thread_message, "seen") == 0);
  CHECK(strstr(ct_last_error(), "this-thread.wav") != NULL);

  /* ---- with a model: golden-tiny-100/vocaset ---- */
  join(golden, shared, "/golden/golden-tiny-100/vocaset");
  join(ck, shared, "/golden/ckpt-tiny-100");
  if (stat(golden, &st) != 0 || stat(ck, &st) != 0) {
    if (required) {
      fprintf(stderr, "CODETALKER_REQUIRE_GOLDEN=1 and shared/ material is missing: %s\n", golden);
      return 1;
    }
    printf("SKIP: shared/golden absent (%s); %d failures in the checks without a model\n", golden, failures);
    return failures ? 1 : 77;
  }
  join(cfg, ck, "/config/vocaset/stage2.yaml");
  join(stage2, ck, "/vocaset/vocaset_stage2.pth.tar");
  join(stage1, ck, "/vocaset/vocaset_stage1.pth.tar");
  join(w2v, ck, "/facebook/wav2vec2-base-960h");
  join(wav, golden, "/input/speech.wav");
  join(tmpl_path, golden, "/input/template.npy");
  o.config = cfg;
  o.vqvae = stage1;
  o.wav2vec2 = w2v;
  join(path, work, "/no-such.pth.tar");
  o.checkpoint = path;
  EXPECT_ERROR("model: missing checkpoint", ct_model_create(&o, &m), CT_ERROR_FILE, "no-such.pth.tar");
  join(path, work, "/garbage.pth.tar");
  write_text(path, "PK not a zip archive, not a checkpoint");
  EXPECT_ERROR("model: malformed checkpoint", ct_model_create(&o, &m), CT_ERROR_FORMAT, "garbage.pth.tar");
  join(path, work, "/no-such-wav2vec2");
  o.checkpoint = stage2;
  o.wav2vec2 = path;
  EXPECT_ERROR("model: missing wav2vec2 folder", ct_model_create(&o, &m), CT_ERROR_FILE, "no-such-wav2vec2");
  o.wav2vec2 = w2v;
  CHECK(m == NULL);
  CHECK(ct_model_create(&o, &m) == CT_OK && m != NULL);
  if (!m) return 1;

  speech = read_f32_npy(join(path, golden, "/input/audio_raw.npy"), &n_speech);
  tmpl = read_f32_npy(tmpl_path, &n_tmpl);
  CHECK((int64_t)n_tmpl == ct_model_vertex_dim(m));
  style.condition = "nobody";
  style.condition2 = NULL;
  style.weight = 1.0;
  EXPECT_ERROR("animate: unknown condition", ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "'nobody'", ct_model_conditions(m)[0],
               ct_model_conditions(m)[ct_model_condition_count(m) - 1]);
  style.condition = ct_model_conditions(m)[0];
  style.condition2 = "nobody2";
  EXPECT_ERROR("animate: unknown condition2", ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "'nobody2'");
  style.condition2 = ct_model_conditions(m)[1];
  style.weight = 1.5;
  EXPECT_ERROR("animate: weight 1.5", ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "outside [0, 1]");
  style.condition2 = NULL;
  style.weight = 1.0;
  EXPECT_ERROR("animate: short audio",
               ct_animate(m, speech, (size_t)ct_model_min_samples(m) - 1, tmpl, n_tmpl, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "audio too short");
  EXPECT_ERROR("animate: template too small", ct_animate(m, speech, n_speech, tmpl, n_tmpl - 3, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "template", "expects 100 vertices");
  EXPECT_ERROR("animate: NULL speech", ct_animate(m, NULL, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "speech");
  EXPECT_ERROR("animate: NULL template", ct_animate(m, speech, n_speech, NULL, n_tmpl, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "template");
  EXPECT_ERROR("animate: NULL style", ct_animate(m, speech, n_speech, tmpl, n_tmpl, NULL, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "style");
  style.condition = NULL;
  EXPECT_ERROR("animate: NULL condition", ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim),
               CT_ERROR_INVALID_ARGUMENT, "style->condition");
  style.condition = ct_model_conditions(m)[0];
  EXPECT_ERROR("animate: NULL out", ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, NULL),
               CT_ERROR_INVALID_ARGUMENT, "out");
  EXPECT_ERROR("animate: cancelled at frame 3",
               ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, stop_at_3, &calls, &anim), CT_CANCELLED,
               "cancel");
  CHECK(calls == 3);
  CHECK(anim.vertices == NULL && anim.frames == 0);

  /* A successful call after all these failures. */
  CHECK(ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim) == CT_OK);
  CHECK(anim.frames > 0 && anim.vertex_dim == (int64_t)n_tmpl && anim.vertices != NULL);
  ct_animation_free(&anim);
  CHECK(ct_load_audio(wav, &pcm, &n_pcm) == CT_OK && pcm != NULL && n_pcm == n_speech);
  ct_free(pcm);
  pcm = NULL;
  n_pcm = 0;
  join(path, work, "/cut-short.wav");
  copy_prefix(wav, path, 3000);
  EXPECT_ERROR("audio: WAV cut short", ct_load_audio(path, &pcm, &n_pcm), CT_ERROR_FORMAT, "cut-short.wav",
               "truncated");
  CHECK(pcm == NULL && n_pcm == 0);

  /* NaN/Inf speech or template: refused by the library, naming what is at fault. */
  {
    const float speech7 = speech[7], tmpl5 = tmpl[5];
    speech[7] = NAN;
    EXPECT_ERROR("animate: NaN speech", ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim),
                 CT_ERROR_INVALID_ARGUMENT, "speech sample 7", "NaN");
    speech[7] = speech7;
    tmpl[5] = INFINITY;
    EXPECT_ERROR("animate: infinite template", ct_animate(m, speech, n_speech, tmpl, n_tmpl, &style, NULL, NULL, &anim),
                 CT_ERROR_INVALID_ARGUMENT, "template vertex 1", "infinite");
    EXPECT_ERROR("stream: infinite template", ct_stream_create(m, tmpl, n_tmpl, &style, NULL, &s),
                 CT_ERROR_INVALID_ARGUMENT, "template vertex 1", "infinite");
    CHECK(s == NULL);
    tmpl[5] = tmpl5;
  }

  /* Streams. */
  EXPECT_ERROR("stream: wrong template", ct_stream_create(m, tmpl, n_tmpl + 3, &style, NULL, &s),
               CT_ERROR_INVALID_ARGUMENT, "vertices");
  CHECK(s == NULL);
  {
    ct_stream_options so;
    ct_stream_options_init(&so);
    CHECK(so.mode == CT_MODE_CACHED && so.window == 32);
    so.mode = CT_MODE_EXACT;
    EXPECT_ERROR("stream: exact mode", ct_stream_create(m, tmpl, n_tmpl, &style, &so, &s), CT_ERROR_INVALID_ARGUMENT,
                 "cannot stream");
    so.mode = CT_MODE_WINDOW;
    so.window = 0;
    EXPECT_ERROR("stream: window 0", ct_stream_create(m, tmpl, n_tmpl, &style, &so, &s), CT_ERROR_INVALID_ARGUMENT,
                 "window");
  }
  style.condition = "nobody";
  EXPECT_ERROR("stream: unknown condition", ct_stream_create(m, tmpl, n_tmpl, &style, NULL, &s),
               CT_ERROR_INVALID_ARGUMENT, "'nobody'");
  style.condition = ct_model_conditions(m)[0];
  CHECK(ct_stream_create(m, tmpl, n_tmpl, &style, NULL, &s) == CT_OK && s != NULL);
  EXPECT_ERROR("push: NULL samples", ct_stream_push(s, NULL, 5, &frames, &nf), CT_ERROR_INVALID_ARGUMENT, "samples");
  CHECK(ct_stream_push(s, NULL, 0, &frames, &nf) == CT_OK && nf == 0 && frames == NULL);
  CHECK(ct_stream_push(s, speech, 100, &frames, &nf) == CT_OK && nf == 0);
  {
    const float speech3 = speech[3];
    speech[3] = -INFINITY;
    EXPECT_ERROR("push: infinite sample", ct_stream_push(s, speech, 100, &frames, &nf), CT_ERROR_INVALID_ARGUMENT,
                 "speech sample 3", "infinite");
    speech[3] = speech3;
  }
  EXPECT_ERROR("finish: shorter than one frame", ct_stream_finish(s, &frames, &nf), CT_ERROR_INVALID_ARGUMENT, "too short");
  EXPECT_ERROR("push after finish", ct_stream_push(s, speech, 100, &frames, &nf), CT_ERROR_STATE, "finish");
  CHECK(ct_stream_finish(s, &frames, &nf) == CT_OK && nf == 0); /* a second finish: no frames */
  ct_stream_destroy(s);
  CHECK(ct_stream_create(m, tmpl, n_tmpl, &style, NULL, &s) == CT_OK);
  CHECK(ct_stream_push(s, speech, n_speech, &frames, &nf) == CT_OK);
  CHECK(ct_stream_finish(s, &frames, &nf) == CT_OK);
  CHECK(ct_stream_frames_emitted(s) > 0);
  ct_stream_destroy(s);

  free(speech);
  free(tmpl);
  ct_model_destroy(m);
  printf("%d failures\n", failures);
  return failures ? 1 : 0;
}
