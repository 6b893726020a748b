#include <torch/torch.h>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/models/wav2vec2.h"
#include "command.h"

namespace codetalker::cli {

Command audio_features_command() {
  struct Args {
    std::string wav, wav2vec2, checkpoint, dataset = "vocaset", out, normalized_out;
    int64_t frames = 0;
  };
  return {"audio-features", "wav2vec2 last hidden state of one clip, as CodeTalker computes it",
          [](CLI::App& sub, const GlobalOptions&) {
            auto a = std::make_shared<Args>();
            sub.add_option("--wav", a->wav, "Speech clip")->required()->check(CLI::ExistingFile);
            sub.add_option("--wav2vec2", a->wav2vec2, "Hugging Face folder (config.json [+ weights])")->check(CLI::ExistingDirectory);
            sub.add_option("--checkpoint", a->checkpoint, "Stage-II checkpoint: weights from its audio_encoder.*")->check(CLI::ExistingFile);
            sub.add_option("--dataset", a->dataset, "vocaset (50->30 fps interpolation) or BIWI (even cut)")
                ->check(CLI::IsMember({"vocaset", "BIWI"}));
            sub.add_option("--frames", a->frames, "Motion frame count (as in training)");
            sub.add_option("--out", a->out, "Hidden states .npy (S, hidden)")->required();
            sub.add_option("--normalized-out", a->normalized_out, "Also write the normalised 16 kHz input .npy");
            return [a]() {
              if (a->wav2vec2.empty() && a->checkpoint.empty())
                throw Error("give --wav2vec2 DIR and/or --checkpoint stage2.pth.tar for the weights");
              Wav2Vec2Model m = load_wav2vec2(a->wav2vec2, a->checkpoint);
              m->eval();
              torch::NoGradGuard ng;
              auto x = io::normalize_speech(io::load_speech_16k(a->wav).samples);
              auto audio = torch::tensor(x).unsqueeze(0);
              auto out = m->forward(audio, a->dataset == "BIWI" ? AudioMode::BIWI : AudioMode::Vocaset, a->frames);
              io::write_npy(a->out, from_tensor(out.last_hidden_state.squeeze(0)));
              if (!a->normalized_out.empty())
                io::write_npy(a->normalized_out, io::Array::from_floats(x, {static_cast<int64_t>(x.size())}));
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
