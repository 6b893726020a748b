/* codetalker C API: speech-driven 3D facial animation (CodeTalker, CVPR 2023).
 *
 * A thin C99 layer over the C++ API of codetalker.h (and of retarget.h / rig.h: a head of
 * any topology, a blendshape rig), for callers that need a C ABI
 * (game-engine plugins, other languages' FFI). Link with -lcodetalker
 * (pkg-config codetalker, or find_package(codetalker) → codetalker::codetalker).
 *
 *   ct_model_options o;
 *   ct_model_options_init(&o);
 *   o.config = "config/synth/stage2.yaml";
 *   o.checkpoint = "models/synth_stage2.pth.tar";
 *   o.vqvae = "models/synth_stage1.pth.tar";
 *   o.wav2vec2 = "config/synth/wav2vec2";
 *   ct_model* m = NULL;
 *   if (ct_model_create(&o, &m) != CT_OK) { fprintf(stderr, "%s\n", ct_last_error()); ... }
 *   ct_face face;   ct_load_face("models/synth_face.ply", NULL, &face);
 *   float* pcm;     size_t n;   ct_load_audio("speech.wav", &pcm, &n);
 *   ct_style style = {"SynthFace_01", NULL, 1.0};
 *   ct_animation a;
 *   ct_animate(m, pcm, n, face.vertices, face.vertices_len, &style, NULL, NULL, &a);
 *   ... a.vertices: a.frames × a.vertex_dim floats at a.fps, template included ...
 *   ct_animation_free(&a);  ct_free(pcm);  ct_face_free(&face);  ct_model_destroy(m);
 *
 * The same animation on a head of another topology (a FIT of `codetalker retarget fit`),
 * then as the weights of a blendshape rig (e.g. ARKit's 52):
 *   ct_retarget* r;  ct_retarget_open("head.fit", &r);
 *   ct_animation head;  ct_retarget_apply(r, a.vertices, a.frames, a.vertex_dim, &head);
 *   ct_rig* rig;  ct_rig_open("character.glb", NULL, &rig);
 *   ct_weights w;  ct_rig_solve(rig, head.vertices, head.frames, head.vertex_dim, &w);
 *   ... w.weights: w.frames × w.targets in [0, 1], named by ct_rig_names / ct_rig_arkit_names ...
 *   ct_weights_free(&w);  ct_animation_free(&head);  ct_rig_destroy(rig);  ct_retarget_destroy(r);
 *
 * Conventions (every function):
 * - Functions that can fail return a ct_status: CT_OK (0) on success, a non-zero status
 *   otherwise. On failure ct_last_error() gives a message naming the file or value at
 *   fault, and output arguments are left in their "empty" state (NULL handles, zeroed
 *   structs): nothing needs freeing after a failed call.
 * - No exception crosses this boundary; out-of-memory is CT_ERROR_OUT_OF_MEMORY.
 * - Strings are NUL-terminated UTF-8 paths or names. Audio is mono 16 kHz float samples
 *   (any scale: it is normalised inside). A template ("neutral face") is V*3 floats
 *   (x0 y0 z0 x1 ...). Frames are vertex_dim = V*3 floats each, the template added.
 * - Buffers this library allocates for the caller are released with the function named
 *   in the comment (ct_free, ct_animation_free, ct_face_free, ct_weights_free); buffers a handle owns are
 *   valid until the next call on that handle, or its destruction.
 * - Thread safety: a ct_model is immutable after ct_model_create; every function taking
 *   a `const ct_model*` may be called from any number of threads at once. A ct_stream
 *   is used by one thread at a time; streams of one model may run in parallel. A
 *   ct_retarget is immutable; a ct_rig too, but for its one stream (ct_rig_solve_next,
 *   ct_rig_reset: one thread at a time). ct_last_error() is per thread.
 */
#ifndef CODETALKER_CODETALKER_C_H
#define CODETALKER_CODETALKER_C_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(__GNUC__)
#define CT_API __attribute__((visibility("default")))
#else
#define CT_API
#endif

/* ------------------------------------------------------------------ statuses */

typedef enum ct_status {
  CT_OK = 0,
  CT_ERROR_INVALID_ARGUMENT = 1, /* NULL where a value is needed, a size or value out of range, an
                                    unknown condition, a wrong template size, audio too short */
  CT_ERROR_FILE = 2,             /* a file or folder cannot be opened (missing, unreadable) */
  CT_ERROR_FORMAT = 3,           /* a file is malformed, or its content does not fit the request */
  CT_ERROR_STATE = 4,            /* the call does not fit the handle's state (push after finish) */
  CT_CANCELLED = 5,              /* the progress callback returned 0 */
  CT_ERROR_OUT_OF_MEMORY = 6,
  CT_ERROR_INTERNAL = 7          /* anything else (a bug: the message says what) */
} ct_status;

/* The message of the last call that failed in this thread ("" when none has). It stays
 * until the next failing call in this thread; a successful call does not clear it. The
 * pointer is valid until the next call into this library from this thread. Thread-safe. */
CT_API const char* ct_last_error(void);

/* A constant name for a status ("CT_OK", "CT_ERROR_FILE", ...; "unknown status" otherwise). */
CT_API const char* ct_status_name(ct_status status);

/* The library version, e.g. "0.1.0" (a constant string). Thread-safe. */
CT_API const char* ct_version(void);

/* Releases a buffer this library returned (ct_load_audio's samples). NULL is ignored. */
CT_API void ct_free(void* buffer);

/* ------------------------------------------------------------------ engine modes */

/* How stage II runs (codetalker/engine_mode.h): EXACT = the released algorithm's outputs
 * (default); WINDOW / CACHED = the stage-I decoder sees the last `window` frames (linear
 * time / constant work per frame, approximate); REFERENCE = the released algorithm as
 * written (slow, for checks). */
typedef enum ct_mode { CT_MODE_EXACT = 0, CT_MODE_WINDOW = 1, CT_MODE_CACHED = 2, CT_MODE_REFERENCE = 3 } ct_mode;

/* "exact", "window", "cached" or "reference"; NULL for a value outside ct_mode. */
CT_API const char* ct_mode_name(ct_mode mode);
/* Parses a mode name into *mode. CT_ERROR_INVALID_ARGUMENT (the message lists the names)
 * for an unknown name; NULL arguments → CT_ERROR_INVALID_ARGUMENT. */
CT_API ct_status ct_mode_parse(const char* name, ct_mode* mode);

/* ------------------------------------------------------------------ model */

/* A loaded model (stage I + stage II + the speech encoder and the weights derived from
 * them). Immutable and thread-safe; see the conventions above. */
typedef struct ct_model ct_model;

typedef struct ct_model_options {
  const char* config;     /* stage-II config (released YAML layout); required */
  const char* checkpoint; /* stage-II checkpoint (.pth.tar); required */
  const char* vqvae;      /* stage-I checkpoint; NULL or "" = the config's vqvae_pretrained_path */
  const char* wav2vec2;   /* Hugging Face wav2vec2 folder (architecture); NULL or "" = config / built-in */
  ct_mode mode;           /* default CT_MODE_EXACT */
  int64_t window;         /* WINDOW / CACHED: stage-I frames seen inside the loop (>= 1); default 32 */
  int threads;            /* > 0: BLAS thread pool size (process-wide); 0 = keep the process setting */
  /* Configs with `decoder ce` only (docs/CE_DECODER.md): 0 / 1 = greedy (the defaults). */
  double temperature;
  double top_p;
  uint64_t seed;
  /* KEY VALUE config overrides: n_overrides strings (an even count), NULL when 0. */
  const char* const* overrides;
  size_t n_overrides;
} ct_model_options;

/* Fills *options with the defaults (every path NULL, mode EXACT, window 32, threads 0,
 * temperature 0, top_p 1, seed 0, no overrides). Call it before setting fields, so that a
 * later version's new fields get their defaults. NULL is ignored. */
CT_API void ct_model_options_init(ct_model_options* options);

/* Loads every checkpoint and prepares the model; *model receives the new handle (NULL on
 * failure), to be released with ct_model_destroy. Errors: NULL options/model/config/
 * checkpoint, window < 1, threads < 0, mode outside ct_mode, an odd override count →
 * CT_ERROR_INVALID_ARGUMENT; a file or folder that cannot be opened → CT_ERROR_FILE; a
 * malformed config or checkpoint, or settings the config does not support (WINDOW/CACHED
 * with decoder ce) → CT_ERROR_FORMAT. Thread-safe (options.threads > 0 changes the
 * process-wide BLAS pool). */
CT_API ct_status ct_model_create(const ct_model_options* options, ct_model** model);

/* Releases a model. Streams made from it stay valid (they keep what they need). NULL is
 * ignored. Must not run while another thread uses the same handle. */
CT_API void ct_model_destroy(ct_model* model);

/* The training subjects usable as styles: ct_model_condition_count() names, each valid
 * while the model lives. ct_model_conditions() returns them as a NULL-terminated array
 * owned by the model. NULL model → 0 / NULL (and ct_last_error says so). Thread-safe. */
CT_API size_t ct_model_condition_count(const ct_model* model);
CT_API const char* const* ct_model_conditions(const ct_model* model);

/* Frames per second of the animation: 30 (VOCASET) or 25 (BIWI); 0 for a NULL model. */
CT_API double ct_model_fps(const ct_model* model);
/* Floats per frame and per template: V*3; 0 for a NULL model. */
CT_API int64_t ct_model_vertex_dim(const ct_model* model);
/* The smallest count of 16 kHz samples that gives one frame; 0 for a NULL model. */
CT_API int64_t ct_model_min_samples(const ct_model* model);
/* The dataset the config names ("vocaset", "BIWI", ...), owned by the model; NULL for NULL. */
CT_API const char* ct_model_dataset(const ct_model* model);

/* ------------------------------------------------------------------ offline animation */

/* The speaking style: a training subject, optionally interpolated with a second one:
 * weight·e(condition) + (1 − weight)·e(condition2), weight in [0, 1]. condition2 NULL or
 * "" = no interpolation (weight must still lie in [0, 1]: give 1). */
typedef struct ct_style {
  const char* condition;
  const char* condition2;
  double weight;
} ct_style;

/* An animation: frames × vertex_dim floats at fps, template included. `vertices` is
 * allocated by the library and released with ct_animation_free. */
typedef struct ct_animation {
  int64_t frames;
  int64_t vertex_dim;
  double fps;
  float* vertices;
} ct_animation;

/* Called after each animated frame with (frames done, frames in total, user). Return
 * non-zero to go on, 0 to cancel (the call then returns CT_CANCELLED). Runs on the thread
 * that called ct_animate; it must not call ct_model_destroy on the model in use. */
typedef int (*ct_progress_fn)(int64_t done, int64_t total, void* user);

/* Animates a face from speech: n_samples mono 16 kHz samples (read, not copied or
 * modified), a template of template_len = V*3 floats, a style; progress may be NULL.
 * *out is zeroed first and, on CT_OK, holds the animation (release with
 * ct_animation_free). Errors (CT_ERROR_INVALID_ARGUMENT unless said): NULL model/speech/
 * template/style/style->condition/out; a template size other than the model's vertex_dim;
 * an unknown condition (the message lists the valid ones); weight outside [0, 1]; fewer
 * than ct_model_min_samples() samples; CT_CANCELLED when progress returned 0. Thread-safe:
 * any number of threads may animate with one model at once. */
CT_API ct_status ct_animate(const ct_model* model, const float* speech, size_t n_samples, const float* template_vertices,
                            size_t template_len, const ct_style* style, ct_progress_fn progress, void* user,
                            ct_animation* out);

/* Releases an animation's vertices and zeroes *animation. NULL is ignored; a zeroed
 * animation is fine (so a failed ct_animate's output may be passed too). */
CT_API void ct_animation_free(ct_animation* animation);

/* ------------------------------------------------------------------ streaming */

/* A live speech stream (regression decoder only): push audio of any size, get the frames
 * it determined. One thread at a time per stream. */
typedef struct ct_stream ct_stream;

typedef struct ct_stream_options {
  int64_t window;     /* stage-I frames seen inside the loop (>= 1); default 32 */
  double chunk_s;     /* audio per encoder call (rounded to 0.1 s VOCASET / 0.04 s BIWI); default -1:
                         the dataset's (0.1 s VOCASET, 0.2 s BIWI) */
  double lookahead_s; /* future audio each call sees; default -1: the dataset's (0.1 s VOCASET, 0.08 s BIWI) */
  double context_s;   /* past audio each call sees; default 1.0 */
  ct_mode mode;       /* CT_MODE_CACHED (default) or CT_MODE_WINDOW */
} ct_stream_options;

/* Fills *options with the defaults above. NULL is ignored. */
CT_API void ct_stream_options_init(ct_stream_options* options);

/* Starts a stream on a model: template of template_len = V*3 floats (copied), a style
 * (copied), options (NULL = defaults). *stream receives the handle (NULL on failure), to be
 * released with ct_stream_destroy; it keeps the model's weights alive, so the model may be
 * destroyed first. Errors: NULL model/template/style/condition/stream, wrong template size,
 * unknown condition, weight outside [0, 1], window < 1, a mode other than WINDOW/CACHED, a
 * decoder-ce model (it cannot stream) → CT_ERROR_INVALID_ARGUMENT. Thread-safe on the model. */
CT_API ct_status ct_stream_create(const ct_model* model, const float* template_vertices, size_t template_len,
                                  const ct_style* style, const ct_stream_options* options, ct_stream** stream);

/* Pushes n_samples mono 16 kHz samples (any count, 0 included; samples may be NULL when
 * n_samples is 0). On CT_OK *frames points to *n_frames frames (n_frames × vertex_dim
 * floats, template added; *frames is NULL when *n_frames is 0), in a buffer the stream owns,
 * valid until the next push/finish/destroy of this stream. Errors: NULL stream/frames/
 * n_frames, NULL samples with n_samples > 0 → CT_ERROR_INVALID_ARGUMENT; a push after
 * ct_stream_finish → CT_ERROR_STATE. */
CT_API ct_status ct_stream_push(ct_stream* stream, const float* samples, size_t n_samples, const float** frames,
                                int64_t* n_frames);

/* Ends the speech: the remaining frames, as ct_stream_push gives them (in all, the stream
 * then has emitted the offline frame count). A second finish gives no frames. Errors: NULL
 * arguments → CT_ERROR_INVALID_ARGUMENT; audio shorter than one frame in all →
 * CT_ERROR_INVALID_ARGUMENT (the stream is finished all the same). */
CT_API ct_status ct_stream_finish(ct_stream* stream, const float** frames, int64_t* n_frames);

/* Releases a stream and its frame buffer. NULL is ignored. */
CT_API void ct_stream_destroy(ct_stream* stream);

/* Algorithmic latency in seconds (audio in → frame out, before compute); 0 for NULL. */
CT_API double ct_stream_latency(const ct_stream* stream);
/* Frames emitted so far; 0 for NULL. */
CT_API int64_t ct_stream_frames_emitted(const ct_stream* stream);
/* Floats per frame (V*3) and frames per second; 0 for NULL. */
CT_API int64_t ct_stream_vertex_dim(const ct_stream* stream);
CT_API double ct_stream_fps(const ct_stream* stream);

/* ------------------------------------------------------------------ files */

/* Reads any audio people record: WAV/FLAC/OGG/MP3, M4A/AAC, Opus/WebM and the audio track
 * of MP4/MOV/MKV videos; channels mixed down to mono by their mean, resampled to 16 kHz.
 * On CT_OK *samples (release with ct_free) holds *n_samples floats; on failure *samples is
 * NULL and *n_samples 0. Errors: NULL arguments → CT_ERROR_INVALID_ARGUMENT; a missing or
 * unreadable file → CT_ERROR_FILE; undecodable audio → CT_ERROR_FORMAT (the message says
 * what was tried). Thread-safe. */
CT_API ct_status ct_load_audio(const char* path, float** samples, size_t* n_samples);

/* A neutral face: vertices_len = V*3 coordinates and, for meshes, triangles_len indices
 * (3 per triangle; triangles NULL and triangles_len 0 for arrays and pickles). Released
 * with ct_face_free. */
typedef struct ct_face {
  float* vertices;
  size_t vertices_len;
  int32_t* triangles;
  size_t triangles_len;
} ct_face;

/* Reads a neutral face: .npy of shape (V, 3) or (V*3,), a .ply or .obj mesh, or a
 * templates .pkl with `subject` (required there, NULL or "" otherwise). *face is zeroed
 * first; on CT_OK release it with ct_face_free. Errors: NULL path/face →
 * CT_ERROR_INVALID_ARGUMENT; a missing or unreadable file → CT_ERROR_FILE; a malformed
 * file, a wrong shape, a subject the pickle lacks (the message lists those it has), a
 * subject given for a non-pickle or missing for a pickle → CT_ERROR_FORMAT. Thread-safe. */
CT_API ct_status ct_load_face(const char* path, const char* subject, ct_face* face);

/* Releases a face's buffers and zeroes *face. NULL or a zeroed face is fine. */
CT_API void ct_face_free(ct_face* face);

/* ------------------------------------------------------------------ retargeting */

/* A FIT file loaded once (codetalker/retarget.h, docs/RETARGET.md): the source template's
 * per-frame motion (frame minus the source template) mapped onto a target head of another
 * topology by one precomputed sparse operator. Make a FIT with `codetalker retarget fit`.
 * Immutable: every function taking a `const ct_retarget*` may run on any number of
 * threads at once. */
typedef struct ct_retarget ct_retarget;

/* Reads a FIT file; *retarget receives the handle (NULL on failure), released with
 * ct_retarget_destroy. Errors: NULL arguments → CT_ERROR_INVALID_ARGUMENT; a missing or
 * unreadable file → CT_ERROR_FILE; a file that is no FIT, of another version or altered →
 * CT_ERROR_FORMAT (the message names the file). Thread-safe. */
CT_API ct_status ct_retarget_open(const char* fit_path, ct_retarget** retarget);

/* Releases a retarget. NULL is ignored. Must not run while another thread uses it. */
CT_API void ct_retarget_destroy(ct_retarget* retarget);

/* Floats per source frame (Vs*3: the model's vertex_dim the fit was made for) and per
 * target frame (Vt*3); 0 for NULL. */
CT_API int64_t ct_retarget_source_dim(const ct_retarget* retarget);
CT_API int64_t ct_retarget_target_dim(const ct_retarget* retarget);

/* The target's rest mesh (the FIT's copy: vertices Vt*3 and its triangles), for rendering
 * or export. *face is zeroed first; on CT_OK release it with ct_face_free. Errors: NULL
 * arguments → CT_ERROR_INVALID_ARGUMENT. Thread-safe. */
CT_API ct_status ct_retarget_target_face(const ct_retarget* retarget, ct_face* face);

/* Maps a clip: n_frames source frames of `width` floats each (read, not copied), template
 * included, e.g. ct_animate's output. *out is zeroed first and, on CT_OK, holds n_frames
 * target frames of vertex_dim = Vt*3 floats in the target's coordinates (release with
 * ct_animation_free); out->fps is 0 (a retarget maps frames: the rate stays the caller's).
 * Errors (CT_ERROR_INVALID_ARGUMENT, the message naming the FIT file): NULL retarget/
 * frames/out, n_frames < 1, a width other than ct_retarget_source_dim, a NaN or infinite
 * value. Thread-safe. */
CT_API ct_status ct_retarget_apply(const ct_retarget* retarget, const float* frames, int64_t n_frames, int64_t width,
                                   ct_animation* out);

/* Maps one streamed frame into a buffer of the caller's (no allocation kept): source_len
 * must be ct_retarget_source_dim and target_len ct_retarget_target_dim. The numbers of
 * ct_retarget_apply for that frame. Errors as ct_retarget_apply; on failure *target is
 * left as it was. Thread-safe (frames need no order: a retarget keeps no state). */
CT_API ct_status ct_retarget_apply_frame(const ct_retarget* retarget, const float* source, size_t source_len,
                                         float* target, size_t target_len);

/* ------------------------------------------------------------------ rigs */

/* A blendshape rig (codetalker/rig.h, docs/RIG.md): per frame of its mesh's vertices, the
 * weights in [0, 1] of its K morph targets whose pose reproduces the frame (bounded least
 * squares with temporal smoothness and a small sparsity term, each frame warm-started
 * from the one before). Thread safety: ct_rig_solve and the accessors may run on any
 * number of threads at once; the streaming solve (ct_rig_solve_next, ct_rig_reset) keeps
 * the handle's one stream and is used by one thread at a time (alongside ct_rig_solve
 * calls, which do not touch it). Open the file twice for two streams. */
typedef struct ct_rig ct_rig;

typedef struct ct_rig_options {
  const char* mesh;   /* the rig's mesh (name or index); NULL or "" = the mesh with the most morph targets */
  double smooth;      /* weight on (w_t - w_{t-1})^2 per target (>= 0); default 0.01 */
  double sparsity;    /* L1 pull towards 0, in weight units (>= 0); default 0.0005 */
  int max_iterations; /* projected Newton steps per frame (>= 1); default 100 */
  double tolerance;   /* stop when no weight moves more than this (> 0); default 1e-7 */
} ct_rig_options;

/* Fills *options with the defaults above (those of codetalker/rig.h). NULL is ignored. */
CT_API void ct_rig_options_init(ct_rig_options* options);

/* Reads a rig: a glTF (.gltf/.glb, meshopt/Draco/quantized), FBX, DAE, ... scene whose
 * chosen mesh has morph targets, in scene (world) coordinates; options NULL = defaults.
 * *rig receives the handle (NULL on failure), released with ct_rig_destroy. Errors: NULL
 * path/rig, options out of range → CT_ERROR_INVALID_ARGUMENT; a missing or unreadable file
 * → CT_ERROR_FILE; a malformed file, an unknown mesh, a mesh without morph targets →
 * CT_ERROR_FORMAT (the message names the file). Thread-safe. */
CT_API ct_status ct_rig_open(const char* path, const ct_rig_options* options, ct_rig** rig);

/* Releases a rig. NULL is ignored. Must not run while another thread uses it. */
CT_API void ct_rig_destroy(ct_rig* rig);

/* Floats per frame (V*3 of the rig's mesh) and the number of targets K; 0 for NULL. */
CT_API int64_t ct_rig_vertex_dim(const ct_rig* rig);
CT_API int64_t ct_rig_target_count(const ct_rig* rig);

/* The K target names as the rig spells them, and per target its ARKit name (jawOpen,
 * eyeBlinkLeft, ...; "" for a name that is no ARKit name, or one an earlier target took),
 * each a NULL-terminated array of K strings owned by the rig; NULL for a NULL rig. */
CT_API const char* const* ct_rig_names(const ct_rig* rig);
CT_API const char* const* ct_rig_arkit_names(const ct_rig* rig);

/* Solved weights: frames × targets floats in [0, 1], row-major, in the order of
 * ct_rig_names (released with ct_weights_free), and how well they reproduce the frames. */
typedef struct ct_weights {
  int64_t frames;
  int64_t targets;
  float* weights;
  double residual_percent; /* 100 |pose(weights) - frames| / |frames - base| over the clip */
  double at_zero_percent;  /* weights of the moving targets at 0, % */
  double at_one_percent;   /* ... at 1 */
} ct_weights;

/* Solves a clip: n_frames frames of `width` floats (read, not copied) of the rig mesh's
 * vertices (e.g. ct_retarget_apply's output onto it), the first solved from rest, each
 * next from the one before. *out is zeroed first; on CT_OK release it with
 * ct_weights_free. Errors (CT_ERROR_INVALID_ARGUMENT, the message naming the rig file):
 * NULL rig/frames/out, n_frames < 1, a width other than ct_rig_vertex_dim, a NaN or
 * infinite value. Thread-safe; it leaves the stream of ct_rig_solve_next alone. */
CT_API ct_status ct_rig_solve(const ct_rig* rig, const float* frames, int64_t n_frames, int64_t width,
                              ct_weights* out);

/* Releases a solution's weights and zeroes *weights. NULL or a zeroed one is fine. */
CT_API void ct_weights_free(ct_weights* weights);

/* Streaming: solves one frame (frame_len = ct_rig_vertex_dim floats) after the previous
 * one given since ct_rig_open or ct_rig_reset, into weights (weights_len =
 * ct_rig_target_count floats of the caller's): frame by frame the numbers of ct_rig_solve
 * on the whole clip. Errors as ct_rig_solve (a wrong weights_len too); a failed frame
 * leaves the stream and *weights as they were. One thread at a time per rig. */
CT_API ct_status ct_rig_solve_next(ct_rig* rig, const float* frame, size_t frame_len, float* weights,
                                   size_t weights_len);

/* Starts the stream over: the next ct_rig_solve_next frame is solved from rest. NULL is
 * ignored. */
CT_API void ct_rig_reset(ct_rig* rig);

#ifdef __cplusplus
}
#endif

#endif /* CODETALKER_CODETALKER_C_H */
