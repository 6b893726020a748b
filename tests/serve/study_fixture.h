// A small study on disk for the serve tests: fake video files (the server
// serves bytes; it does not decode them) and study.yaml.
#pragma once

#include <string>

#include "codetalker/serve/study.h"

namespace codetalker::test {

// <dir>/videos/pNN_{a,b}.mp4 holding "video <id> <side>" and <dir>/study.yaml
// with `pairs` pairs of methods Alpha (a) and Beta (b). Returns load_study().
serve::Study make_fake_study(const std::string& dir, int pairs, int max_plays = 2);

}  // namespace codetalker::test

namespace codetalker::test {

// Predictions of two "methods" for `clips` clips of `frames` frames on the
// bundled face (models/synth_face.ply): <dir>/A/clipN.npy, <dir>/B/clipN.npy
// (the mouth opening with different amplitudes) and <dir>/wav/clipN.wav (a tone).
void make_prediction_dirs(const std::string& dir, int clips, int frames);
std::string bundled_face();

}  // namespace codetalker::test
