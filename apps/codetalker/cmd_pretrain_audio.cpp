#include <cstdio>

#include "codetalker/train/audio_pretrain.h"
#include "command.h"

namespace codetalker::cli {

Command pretrain_audio_command() {
  return {"pretrain-audio",
          "Pretrain a small wav2vec2 speech encoder on synthetic speech (viseme targets) for stage II",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto o = std::make_shared<train::AudioPretrainOptions>();
            sub.add_option("--arch", o->arch, "Folder with the encoder's config.json (e.g. config/synth/wav2vec2)")
                ->required();
            sub.add_option("--out", o->out, "Folder to write (config.json + pytorch_model.bin)")->required();
            sub.add_option("--clips", o->clips, "Training clips to synthesise")->check(CLI::PositiveNumber)->capture_default_str();
            sub.add_option("--epochs", o->epochs, "Epochs over the clips")->check(CLI::PositiveNumber)->capture_default_str();
            sub.add_option("--lr", o->lr, "AdamW learning rate")->capture_default_str();
            sub.add_option("--seed", o->seed, "Seed for texts, voices and initialisation")->capture_default_str();
            sub.footer(
                "Clips are random word sequences from the synthetic training sentences (1-40), in random eSpeak\n"
                "voices, pitches and rates; targets are their jaw/rounding/spread/closure curves at 30 fps. Use\n"
                "the folder as wav2vec2model_path when training stage II.");
            return [o, &g]() {
              o->quiet = g.quiet;
              const auto r = train::pretrain_audio_encoder(*o);
              std::printf("pretrain-audio: %lld steps in %.0f s; train MSE %.5f -> %.5f; held-out MSE %.5f "
                          "(variance %.5f, R^2 %.3f); wrote %s\n",
                          static_cast<long long>(r.steps), r.seconds, r.first_epoch_loss, r.final_epoch_loss,
                          r.heldout_loss, r.heldout_variance, 1.0 - r.heldout_loss / r.heldout_variance, o->out.c_str());
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
