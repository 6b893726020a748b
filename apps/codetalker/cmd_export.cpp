// codetalker export: an animation .npy + its face mesh → glTF 2.0 binary (.glb) with
// morph targets and an animation channel (docs/EXPORT.md).
#include "codetalker/data/traits.h"
#include "codetalker/export/gltf.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/render/animation.h"
#include "command.h"
#include "glb_output.h"

namespace codetalker::cli {

Command export_command() {
  struct Args {
    std::string vertices, mesh, wav, out, interpolation = "linear";
    double fps = 0, tolerance = 1e-4;
    int64_t basis = -1;
  };
  return {"export", "Write an animation as glTF 2.0 (.glb): the face with morph targets and an animation",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<Args>();
            sub.add_option("--vertices", a->vertices, "Animation .npy (T, V*3) or (T, V, 3), template included")
                ->required()
                ->check(CLI::ExistingFile);
            sub.add_option("--mesh", a->mesh, "The face (.ply/.obj): its triangles, and its vertices as the rest pose")
                ->required()
                ->check(CLI::ExistingFile);
            sub.add_option("--wav", a->wav, "Speech to copy beside the .glb (same stem) and reference in its extras")
                ->check(CLI::ExistingFile);
            sub.add_option("--fps", a->fps, "Frame rate (default: 25 for BIWI's 23370 vertices, else 30)")
                ->check(CLI::PositiveNumber);
            sub.add_option("--basis", a->basis,
                           "Morph targets: K PCA targets, or 0 = one per frame (default: the fewest PCA targets "
                           "within --tolerance)")
                ->check(CLI::NonNegativeNumber);
            sub.add_option("--tolerance", a->tolerance,
                           "Default basis: max vertex error allowed, relative to the face's bounding-box diagonal")
                ->check(CLI::PositiveNumber)
                ->capture_default_str();
            sub.add_option("--interpolation", a->interpolation, "Animation sampler: linear or step")
                ->check(CLI::IsMember({"linear", "step"}))
                ->capture_default_str();
            sub.add_option("--out", a->out, "Output .glb")->required();
            return [a, &g]() {
              io::OutputSet outputs;  // the .glb and the speech copied beside it: both or neither
              const std::string out = outputs.stage(a->out);
              const io::Mesh mesh = io::read_mesh(a->mesh);
              const render::Animation anim = render::load_animation(a->vertices, mesh.num_vertices());
              double fps = a->fps;
              if (fps == 0) {
                const data::DatasetTraits* t = data::dataset_traits_for_vertices(mesh.num_vertices());
                fps = t ? t->fps : data::vocaset_traits().fps;
              }
              if (!a->wav.empty()) check_speech(a->wav, anim.num_frames, fps, g.quiet);
              exporter::GlbInput in;
              in.base = mesh.vertices;
              in.faces = mesh.faces;
              in.frames = anim.frames.data();
              in.num_frames = anim.num_frames;
              in.fps = fps;
              in.basis = a->basis;
              in.tolerance = a->tolerance;
              in.interpolation = exporter::parse_interpolation(a->interpolation);
              in.frames_name = a->vertices;
              in.mesh_name = a->mesh;
              const exporter::GlbStats gs = write_glb_file(in, out, a->wav);
              outputs.commit();
              if (!g.quiet) print_glb_written(gs, a->out, a->wav);
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
