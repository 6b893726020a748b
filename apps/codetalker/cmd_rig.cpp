// codetalker rig solve: a vertex animation of a rig's mesh -> its blendshape weights per
// frame, as JSON, a Live Link Face CSV or the rig scene animated (.glb) (docs/RIG.md). Flags
// only; the work is in src/rig and src/export.
#include <cstdio>
#include <string>

#include "codetalker/export/character.h"
#include "codetalker/export/gltf_scene.h"
#include "codetalker/io/error.h"
#include "codetalker/io/scene.h"
#include "codetalker/render/animation.h"
#include "codetalker/rig.h"
#include "codetalker/rig/arkit.h"
#include "codetalker/rig/blinks.h"
#include "codetalker/rig/weights_file.h"
#include "command.h"
#include "glb_output.h"

namespace codetalker::cli {

namespace {

std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const std::string& n : names) out += (out.empty() ? "" : ", ") + n;
  return out;
}

struct SolveArgs {
  std::string rig, mesh, vertices, out, wav, interpolation = "linear";
  double fps = 30;
  rig::SolveOptions options;
  bool blinks = false;
  rig::BlinkOptions blink;
};

int run_solve(const SolveArgs& a, bool quiet) {
  const bool glb = rig::weights_format(a.out) == rig::WeightsFormat::Glb;  // refuses another extension before any work
  if (!a.wav.empty() && !glb) throw Error("--wav " + a.wav + ": the speech goes beside a .glb only (--out " + a.out + ")");
  const exporter::Interpolation interpolation = exporter::parse_interpolation(a.interpolation);
  const io::Scene scene = io::read_scene(a.rig);
  const size_t mesh = io::pick_scene_mesh(scene, a.mesh);
  const rig::Rig rig(rig::blendshapes_of(scene, mesh), a.options);
  const render::Animation anim = render::load_animation(a.vertices, rig.num_vertices());
  if (!a.wav.empty()) check_speech(a.wav, anim.num_frames, a.fps, quiet);
  rig::Solution solution = rig.solve(anim.frames.data(), anim.num_frames, rig.num_vertices() * 3, a.vertices);
  // After the solve: the report's residual is the solve's; blinks deliberately move off the frames.
  const int64_t blinks = a.blinks ? rig::add_blinks(solution, a.fps, a.blink) : 0;
  exporter::SceneGlbStats glb_stats;
  if (glb) {
    exporter::SceneGlbInput in =
        exporter::rig_scene_input(scene, mesh, solution.names, solution.weights.data(), solution.num_frames, a.fps);
    in.interpolation = interpolation;
    in.frames_name = a.vertices;
    glb_stats = exporter::write_scene_glb(in, a.out, a.wav);
  } else {
    rig::write_weights(a.out, solution, a.fps);
  }
  if (quiet) return 0;
  const rig::SolveReport& r = solution.report;
  const rig::ArkitMapping map = rig::map_to_arkit(solution.names);
  std::printf("rig %s, mesh %s: %lld vertices, %lld targets\n", a.rig.c_str(), rig.shapes().mesh.c_str(),
              static_cast<long long>(rig.num_vertices()), static_cast<long long>(rig.num_targets()));
  if (!r.inactive.empty())
    std::printf("  %zu targets move no vertex of this mesh (left at 0): %s\n", r.inactive.size(), joined(r.inactive).c_str());
  if (!map.unmapped.empty())
    std::printf("  %zu names are no ARKit name (left out of the CSV): %s\n", map.unmapped.size(), joined(map.unmapped).c_str());
  if (!map.duplicates.empty())
    std::printf("  %zu names repeat an ARKit name another target took: %s\n", map.duplicates.size(),
                joined(map.duplicates).c_str());
  std::printf("solved %lld frames in %.3f s (%.0f frames/s, %.1f steps/frame): residual %.3f %% of the motion "
              "(largest vertex error %.3g, motion RMS %.3g), weights at 0: %.1f %%, at 1: %.1f %%\n",
              static_cast<long long>(r.frames), r.seconds, r.seconds > 0 ? double(r.frames) / r.seconds : 0.0,
              r.mean_iterations, r.residual_percent, r.max_vertex_error, r.motion_rms, r.at_zero_percent,
              r.at_one_percent);
  if (a.blinks) std::printf("added %lld blinks (seed %llu) on eyeBlink*\n", static_cast<long long>(blinks),
                            static_cast<unsigned long long>(a.blink.seed));
  if (glb) std::printf("%s\n", exporter::describe(glb_stats, a.out).c_str());
  else std::printf("wrote %s\n", a.out.c_str());
  return 0;
}

}  // namespace

Command rig_command() {
  return {"rig", "Drive a blendshape rig: solve its morph-target weights (ARKit-52) from a vertex animation",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<SolveArgs>();
            sub.require_subcommand(1);
            CLI::App* solve = sub.add_subcommand("solve", "Per frame, the rig's weights in [0, 1] that reproduce the frames");
            solve->add_option("--rig", a->rig, "The rig: .glb/.gltf/.fbx/... whose mesh has morph targets")
                ->required()
                ->check(CLI::ExistingFile);
            solve->add_option("--rig-mesh", a->mesh, "Mesh of the rig, by name or index (default: most morph targets)");
            solve->add_option("--vertices", a->vertices, "Frames of that mesh's vertices (T, V*3) or (T, V, 3), same coordinates")
                ->required()
                ->check(CLI::ExistingFile);
            solve->add_option("--fps", a->fps, "Frame rate of the frames")->check(CLI::PositiveNumber)->capture_default_str();
            solve->add_option("--smooth", a->options.smooth, "Temporal smoothness S: weight on (w_t - w_{t-1})^2, per target")
                ->check(CLI::NonNegativeNumber)
                ->capture_default_str();
            solve->add_option("--sparsity", a->options.sparsity, "L1 pull towards 0, in weight units")
                ->check(CLI::NonNegativeNumber)
                ->capture_default_str();
            solve->add_flag("--blinks", a->blinks, "Add natural blinks (17/min, 200-400 ms, seeded) on the eyeBlink targets");
            solve->add_option("--seed", a->blink.seed, "Seed of --blinks")->capture_default_str();
            solve->add_option("--out", a->out,
                              "Weights: .json (rig names, ARKit map), .csv (Live Link Face) or .glb (the rig scene "
                              "animated by them)")
                ->required();
            solve->add_option("--wav", a->wav, "Speech to put beside a .glb")->check(CLI::ExistingFile);
            solve->add_option("--interpolation", a->interpolation, "A .glb's weights between frames: linear or step")
                ->check(CLI::IsMember({"linear", "step"}))
                ->capture_default_str();
            return [a, &g, solve]() { return solve->parsed() ? run_solve(*a, g.quiet) : 1; };
          }};
}

}  // namespace codetalker::cli
