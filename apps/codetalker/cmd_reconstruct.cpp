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
              VQAutoEncoder m = load_vq_autoencoder(vq_config_from(cfg), a->checkpoint);
              auto tmpl = torch::tensor(a->face.load());
              auto verts = to_tensor(io::read_npy(a->vertices).astype(io::DType::F32));
              verts = verts.reshape({verts.size(0), -1});
              torch::Tensor codes;
              auto recon = reconstruct_sequence(m, verts, tmpl, a->codes.empty() ? nullptr : &codes);
              io::write_npy(a->out, from_tensor(recon));
              if (!a->codes.empty()) io::write_npy(a->codes, from_tensor(codes.to(torch::kLong)));
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
