/* Animates a face from a speech clip through the C API (codetalker_c.h only) and writes
 * the animation as float32 .npy of shape (T, V*3): the same file `codetalker predict`
 * writes for the same inputs.
 *
 *   ct_animate_c CONFIG STAGE2 STAGE1 WAV2VEC2_DIR WAV TEMPLATE OUT.npy CONDITION [CONDITION2 WEIGHT]
 *
 * TEMPLATE: .npy (V,3) or (V*3,), .ply or .obj. WAV: any audio ct_load_audio reads.
 * Exit status 0 on success; on failure the library's message on stderr, exit 1, and no
 * OUT.npy (it is written to a temporary file beside it and renamed into place). */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "codetalker/codetalker_c.h"

static int fail_with(const char* what) {
  fprintf(stderr, "ct_animate_c: %s\n", what);
  return 1;
}

static int on_frame(int64_t done, int64_t total, void* user) {
  (void)user;
  if (isatty(2)) fprintf(stderr, "\ranimate %lld/%lld frames", (long long)done, (long long)total);
  if (done == total && isatty(2)) fputc('\n', stderr);
  return 1; /* non-zero: go on */
}

/* The .npy header (format 1.0) of a C-ordered little-endian float32 (rows, cols) array,
 * padded with spaces and a newline to a multiple of 64 bytes, as numpy writes it. */
static size_t npy_header(char* out, size_t cap, int64_t rows, int64_t cols) {
  char dict[128];
  int len = snprintf(dict, sizeof dict, "{'descr': '<f4', 'fortran_order': False, 'shape': (%lld, %lld), }",
                     (long long)rows, (long long)cols);
  size_t total, hlen;
  if (len < 0 || (size_t)len >= sizeof dict) return 0;
  total = (10 + (size_t)len + 1 + 63) / 64 * 64;
  hlen = total - 10;
  if (total > cap) return 0;
  memcpy(out, "\x93NUMPY\x01\x00", 8);
  out[8] = (char)(hlen & 0xff);
  out[9] = (char)(hlen >> 8);
  memcpy(out + 10, dict, (size_t)len);
  memset(out + 10 + len, ' ', hlen - (size_t)len - 1);
  out[total - 1] = '\n';
  return total;
}

static int little_endian(void) {
  const uint16_t one = 1;
  return *(const unsigned char*)&one == 1;
}

/* Writes the animation to path via "<path>.tmp.<pid>" + rename; 0 on success. */
static int write_npy(const char* path, const ct_animation* a) {
  char header[256], tmp[4096];
  const size_t hn = npy_header(header, sizeof header, a->frames, a->vertex_dim);
  const size_t n = (size_t)(a->frames * a->vertex_dim);
  FILE* f;
  int ok;
  if (!little_endian()) return fail_with("this example writes little-endian .npy only");
  if (hn == 0 || snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid()) >= (int)sizeof tmp)
    return fail_with("output path too long");
  f = fopen(tmp, "wb");
  if (!f) {
    fprintf(stderr, "ct_animate_c: %s: cannot create: %s\n", tmp, strerror(errno));
    return 1;
  }
  ok = fwrite(header, 1, hn, f) == hn && fwrite(a->vertices, sizeof(float), n, f) == n;
  ok = fflush(f) == 0 && ok;
  ok = fclose(f) == 0 && ok;
  if (!ok || rename(tmp, path) != 0) {
    fprintf(stderr, "ct_animate_c: %s: write failed: %s\n", path, strerror(errno));
    remove(tmp);
    return 1;
  }
  return 0;
}

int main(int argc, char** argv) {
  ct_model_options opts;
  ct_model* model = NULL;
  ct_face face;
  float* speech = NULL;
  size_t n_speech = 0;
  ct_style style;
  ct_animation anim;
  int rc = 1;

  if (argc != 9 && argc != 11) {
    fprintf(stderr,
            "usage: %s CONFIG STAGE2 STAGE1 WAV2VEC2_DIR WAV TEMPLATE OUT.npy CONDITION [CONDITION2 WEIGHT]\n"
            "  writes the animation (T, V*3) float32 of WAV on TEMPLATE (.npy/.ply/.obj) in style CONDITION\n"
            "  (or WEIGHT*CONDITION + (1-WEIGHT)*CONDITION2); codetalker %s\n",
            argv[0], ct_version());
    return 2;
  }
  style.condition = argv[8];
  style.condition2 = argc == 11 ? argv[9] : NULL;
  style.weight = 1.0;
  if (argc == 11) {
    char* end = NULL;
    style.weight = strtod(argv[10], &end);
    if (end == argv[10] || *end != '\0') return fail_with("WEIGHT must be a number in [0, 1]");
  }
  memset(&face, 0, sizeof face);
  memset(&anim, 0, sizeof anim);

  ct_model_options_init(&opts);
  opts.config = argv[1];
  opts.checkpoint = argv[2];
  opts.vqvae = argv[3];
  opts.wav2vec2 = argv[4];
  if (ct_model_create(&opts, &model) != CT_OK || ct_load_audio(argv[5], &speech, &n_speech) != CT_OK ||
      ct_load_face(argv[6], NULL, &face) != CT_OK ||
      ct_animate(model, speech, n_speech, face.vertices, face.vertices_len, &style, on_frame, NULL, &anim) != CT_OK) {
    fail_with(ct_last_error());
  } else if (write_npy(argv[7], &anim) == 0) {
    fprintf(stderr, "wrote %s: %lld frames at %.0f fps (%lld vertices)\n", argv[7], (long long)anim.frames, anim.fps,
            (long long)(anim.vertex_dim / 3));
    rc = 0;
  }
  ct_animation_free(&anim);
  ct_face_free(&face);
  ct_free(speech);
  ct_model_destroy(model);
  return rc;
}
