// Pretraining a small wav2vec 2.0 speech encoder on synthetic speech.
//
// The released pipeline starts stage II from facebook/wav2vec2-base-960h, an
// encoder that already recognises speech. The bundled demo model is too small
// for those weights and trains on 240 clips only, so its encoder is first taught
// the speech → mouth mapping on a larger pool of freshly synthesised eSpeak NG
// clips: random word sequences (from the words of training sentences 1–40,
// never the held-out ones), many voices, pitches and rates, each with its
// phoneme-timed viseme curves (jaw, rounding, spread, closure at 30 fps, neutral
// style) as regression targets through a linear head. The result is a Hugging
// Face-style folder (config.json + pytorch_model.bin, Wav2Vec2Model key names)
// that stage II loads as its wav2vec2model_path.
#pragma once

#include <cstdint>
#include <string>

namespace codetalker::train {

struct AudioPretrainOptions {
  std::string arch;  // folder with the encoder's config.json (architecture)
  std::string out;   // folder written: config.json + pytorch_model.bin
  int clips = 400;   // training clips synthesised (plus clips / 10 for the held-out check)
  int epochs = 8;
  double lr = 5e-4;
  uint64_t seed = 7;
  bool quiet = false;
};

struct AudioPretrainReport {
  int64_t steps = 0;
  double seconds = 0;
  double first_epoch_loss = 0, final_epoch_loss = 0;  // training MSE per viseme channel
  double heldout_loss = 0;      // MSE on unseen word sequences and voices
  double heldout_variance = 0;  // MSE of predicting the held-out mean (1 − loss/variance = R²)
};

AudioPretrainReport pretrain_audio_encoder(const AudioPretrainOptions& o);

}  // namespace codetalker::train
