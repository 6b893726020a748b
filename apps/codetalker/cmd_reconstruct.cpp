#include <torch/torch.h>

#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/pickle.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage1.h"
#include "command.h"
#include "config_args.h"

namespace codetalker::cli {

Command reconstruct_command() {
  struct Args {
    std::string config, checkpoint, vertices, templates, subject, tmpl, out, codes;
  };
  return {"reconstruct", "Encode and decode one vertex sequence with a stage-I model",
          [](CLI::App& sub, const GlobalOptions&) {
            auto a = std::make_shared<Args>();
            sub.add_option("--config", a->config, "Stage-I config")->required()->check(CLI::ExistingFile);
            sub.add_option("--checkpoint", a->checkpoint, "Stage-I checkpoint (.pth.tar)")->required()->check(CLI::ExistingFile);
            sub.add_option("--vertices", a->vertices, "Sequence .npy (T, V*3)")->required()->check(CLI::ExistingFile);
            auto* t = sub.add_option("--templates", a->templates, "templates.pkl (with --subject)")->check(CLI::ExistingFile);
            sub.add_option("--subject", a->subject, "Subject key in --templates")->needs(t);
            auto* tf = sub.add_option("--template", a->tmpl, "Template .ply/.obj mesh or .npy (V,3)/(V*3,)")->check(CLI::ExistingFile);
            t->excludes(tf);
            sub.add_option("--out", a->out, "Reconstruction .npy (T, V*3)")->required();
            sub.add_option("--codes", a->codes, "Also write the code indices (T, H) int64 .npy");
            return [a]() {
              io::Config cfg = io::Config::load(a->config);
              register_extra_keys(cfg);
              VQAutoEncoder m = load_vq_autoencoder(vq_config_from(cfg), a->checkpoint);
              torch::Tensor tmpl;
              if (!a->tmpl.empty()) {
                tmpl = load_template(a->tmpl);
              } else if (!a->templates.empty()) {
                if (a->subject.empty()) throw Error("--templates needs --subject");
                auto all = io::pickle::load_array_dict(a->templates);
                auto it = all.find(a->subject);
                if (it == all.end()) throw FormatError(a->templates, "no subject '" + a->subject + "'");
                tmpl = to_tensor(it->second.astype(io::DType::F32)).reshape({-1});
              } else {
                throw Error("give the neutral face: --template FILE or --templates T.pkl --subject S");
              }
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
