// Inputs and C++ reference outputs of tests/python/test_characters.py, made with the test
// support the C++ tests use (tests/support/character_fixtures.h, tests/rig/rig_curves.h):
//   write_character_fixtures OUT_DIR [FACECAP_GLB]
// OUT_DIR/small.fit, source_clip.npy (T, Vs*3) and target_clip.npy (the C++ Retarget's
// output); with the facecap rig also facecap_truth.npy (T, K known weight curves),
// facecap_frames.npy (T, V*3, their pose) and facecap_solved.npy (the C++ Rig's solve).
#include <cstdio>
#include <exception>
#include <string>

#include "../rig/rig_curves.h"
#include "character_fixtures.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/retarget.h"
#include "codetalker/rig.h"
#include "test_support.h"

using namespace codetalker;

int main(int argc, char** argv) {
  if (argc < 2 || argc > 3) {
    std::fprintf(stderr, "usage: %s OUT_DIR [FACECAP_GLB]\n", argv[0]);
    return 2;
  }
  try {
    const std::string out = argv[1];
    const io::Mesh source = io::read_mesh(test::source_dir() + "/models/synth_face.ply");
    retarget::write_fit(out + "/small.fit", test::small_fit(source, "synth_face.ply"));
    const retarget::Retarget r(out + "/small.fit");
    const int64_t T = 10, ws = 3 * r.source_vertices(), wt = 3 * r.target_vertices();
    const std::vector<float> clip = test::source_clip(source, T);
    io::write_npy(out + "/source_clip.npy", io::Array::from_floats(clip, {T, ws}));
    io::write_npy(out + "/target_clip.npy", io::Array::from_floats(r.apply(clip.data(), T, ws), {T, wt}));
    if (argc == 3) {
      const rig::Rig rig = rig::Rig::load(argv[2]);
      const int64_t F = 300, K = rig.num_targets(), W = 3 * rig.num_vertices();
      const std::vector<float> truth = test::known_weight_curves(F, K), frames = test::frames_of(rig, truth, F);
      io::write_npy(out + "/facecap_truth.npy", io::Array::from_floats(truth, {F, K}));
      io::write_npy(out + "/facecap_frames.npy", io::Array::from_floats(frames, {F, W}));
      io::write_npy(out + "/facecap_solved.npy", io::Array::from_floats(rig.solve(frames.data(), F, W).weights, {F, K}));
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "write_character_fixtures: %s\n", e.what());
    return 1;
  }
  return 0;
}
