#include <torch/torch.h>

#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage1.h"
#include "command.h"
#include "config_args.h"
#include "template_args.h"

namespace codetalker::cli {

Command reconstruct_command() {
  struct Args {
    std::string config, checkpoint, vertices, out, codes;
    TemplateArgs face;
  };
  return {"reconstruct", "Encode and decode one vertex sequence with a stage-I model",
          [](CLI::App& sub, const GlobalOptions&) {
            auto a = std::make_shared<Args>();
            sub.add_option("--config", a->config, "Stage-I config")->required()->check(CLI::ExistingFile);
            sub.add_option("--checkpoint", a->checkpoint, "Stage-I checkpoint (.pth.tar)")->required()->check(CLI::ExistingFile);
            sub.add_option("--vertices", a->vertices, "Sequence .npy (T, V*3)")->required()->check(CLI::ExistingFile);
            a->face.add_to(sub);
            sub.add_option("--out", a->out, "Reconstruction .npy (T, V*3)")->required();
            sub.add_option("--codes", a->codes, "Also write the code indices (T, H) int64 .npy");
            return [a]() {
              io::Config cfg = io::Config::load(a->config);
              register_extra_keys(cfg);
              const VQConfig vc = vq_config_from(cfg);
              VQAutoEncoder m = load_vq_autoencoder(vc, a->checkpoint);
              auto tmpl = torch::tensor(a->face.load(vc.in_dim / 3));
              const io::Array frames = io::read_npy(a->vertices);
              if (frames.ndim() < 2 || frames.shape[0] == 0 || frames.numel() != frames.shape[0] * vc.in_dim)
                throw FormatError(a->vertices, "shape " + frames.shape_str() + " is not (T, " + std::to_string(vc.in_dim) +
                                                   ") or (T, " + std::to_string(vc.in_dim / 3) +
                                                   ", 3): the model's faces have " + std::to_string(vc.in_dim / 3) +
                                                   " vertices");
              auto verts = to_tensor(frames.astype(io::DType::F32)).reshape({frames.shape[0], vc.in_dim});
              torch::Tensor codes;
              auto recon = reconstruct_sequence(m, verts, tmpl, a->codes.empty() ? nullptr : &codes);
              io::write_npy(a->out, from_tensor(recon));
              if (!a->codes.empty()) io::write_npy(a->codes, from_tensor(codes.to(torch::kLong)));
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
