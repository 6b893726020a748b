// codetalker retarget fit | apply: the model's animation on a head of any topology
// (docs/RETARGET.md). Flags only; the work is in src/retarget.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "codetalker/export/character.h"
#include "codetalker/export/gltf_scene.h"
#include "codetalker/io/error.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"
#include "checkout.h"
#include "command.h"
#include "glb_output.h"

namespace codetalker::cli {

namespace {

bool ends_with(const std::string& s, const std::string& e) {
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

int run_fit(const std::string& source_path, const std::string& target_path, const std::string& target_mesh,
            const std::string& landmarks, bool force, bool no_cut, bool no_png, const std::string& out, bool quiet) {
  const io::Scene source_scene = io::read_scene(source_path);
  const io::Scene target_scene = io::read_scene(target_path);
  const io::SceneMesh& source = source_scene.meshes[io::pick_scene_mesh(source_scene, "")];
  const io::SceneMesh& target = target_scene.meshes[io::pick_scene_mesh(target_scene, target_mesh)];
  retarget::FitOptions options;
  options.force = force;
  options.quiet = quiet;
  options.cut = !no_cut;
  if (!landmarks.empty()) {  // entries naming only a target take their source from the template's default set
    const std::filesystem::path root = checkout_root_with("models/landmarks");
    const std::vector<retarget::Landmark> defaults =
        root.empty() ? std::vector<retarget::Landmark>{}
                     : retarget::default_landmarks((root / "models/landmarks").string(), source.num_vertices());
    options.landmarks = retarget::read_landmarks(landmarks, source.num_vertices(), target.num_vertices(), defaults);
  }
  if (!quiet)
    std::fprintf(stderr, "fitting %s (%lld vertices) onto %s mesh %s (%lld vertices)...\n", source_path.c_str(),
                 static_cast<long long>(source.num_vertices()), target_path.c_str(), target.name.c_str(),
                 static_cast<long long>(target.num_vertices()));
  const retarget::Fit fit = retarget::fit(source.as_mesh(), source_path, target.as_mesh(), target_path, target.name, options);
  retarget::write_fit(out, fit);
  std::string png;
  if (!no_png) {
    png = std::filesystem::path(out).replace_extension(".png").string();
    if (png == out) png = out + ".png";
    retarget::write_fit_png(png, fit);
  }
  std::cout << retarget::describe(fit.report) << "wrote " << out << ", " << out << ".json" << (png.empty() ? "" : ", " + png)
            << "\n";
  return 0;
}

int run_apply(const std::string& fit_path, const std::string& vertices, const std::string& out, const std::string& scene,
              const std::string& obj_dir, const std::string& wav, const std::string& preview, double fps, bool quiet) {
  const retarget::Retarget rt(fit_path);
  const io::Array anim = io::read_npy(vertices);
  if (anim.ndim() < 2 || anim.shape[0] < 1)
    throw FormatError(vertices, "expected an animation (T, V*3) or (T, V, 3), got shape " + anim.shape_str());
  int64_t width = 1;
  for (size_t k = 1; k < anim.shape.size(); ++k) width *= anim.shape[k];
  const std::vector<float> frames = anim.to_floats();
  for (float v : frames)
    if (!std::isfinite(v)) throw FormatError(vertices, "holds a value that is not finite");
  const int64_t t = anim.shape[0];
  const std::vector<float> target = rt.apply(frames.data(), t, width, vertices);
  const int64_t vt = rt.target_vertices();
  const retarget::Fit& fit = rt.fit();
  const auto inside = static_cast<int64_t>(rt.inside_vertices().size());
  if (!quiet && inside > 0)
    std::cout << inside << " vertices of separate pieces inside the head (teeth, tongue, eyeballs) move rigidly: "
              << rt.jaw_following_vertices() << " with the jaw, " << inside - rt.jaw_following_vertices() << " with the skull\n";
  if (ends_with(out, ".glb")) {
    // The whole target scene: the head retargeted, its other meshes moved with it.
    const std::string scene_path = scene.empty() ? fit.target_name : scene;
    if (!std::filesystem::exists(scene_path))
      throw FormatError(scene_path, "the fit's target scene is not there (--scene names where it is)");
    if (!wav.empty()) check_speech(wav, t, fps, quiet);
    exporter::SceneGlbInput options;
    options.fps = fps;
    options.frames_name = vertices;
    const exporter::SceneGlbInput in =
        exporter::retarget_scene_input(io::read_scene(scene_path), fit, target.data(), t, options);
    const exporter::SceneGlbStats stats = exporter::write_scene_glb(in, out, wav);
    if (!quiet) std::cout << exporter::describe(stats, out) << "\n";
  } else if (ends_with(out, ".npy")) {
    io::write_npy(out, io::Array::from_floats(target, {t, 3 * vt}));
    if (!quiet) std::cout << "wrote " << out << ": " << t << " frames, " << vt << " vertices\n";
  } else {
    throw Error("--out " + out + ": must end in .npy or .glb");
  }
  if (!obj_dir.empty()) {
    std::filesystem::create_directories(obj_dir);
    for (int64_t i = 0; i < t; ++i) {
      char name[32];
      std::snprintf(name, sizeof name, "/%06lld.obj", static_cast<long long>(i));
      io::write_obj_vertices(obj_dir + name, target.data() + i * 3 * vt, vt, fit.target_triangles);
    }
  }
  if (!preview.empty()) {  // the frame that moves most from the rest pose
    int64_t best = 0;
    double most = -1;
    for (int64_t i = 0; i < t; ++i) {
      double s = 0;
      for (int64_t k = 0; k < 3 * vt; ++k) s += std::abs(target[static_cast<size_t>(i * 3 * vt + k)] - fit.target_rest[static_cast<size_t>(k)]);
      if (s > most) most = s, best = i;
    }
    retarget::write_frame_png(preview, fit, target.data() + best * 3 * vt);
    if (!quiet) std::cout << "wrote " << preview << " (frame " << best << ")\n";
  }
  return 0;
}

}  // namespace

Command retarget_command() {
  struct Args {
    std::string source, target, target_mesh, landmarks, out, fit, vertices, scene, obj_dir, wav, preview;
    bool force = false, no_cut = false, no_png = false;
    double fps = 30;
  };
  return {"retarget", "Animate a head of any topology: fit the model's template onto it, transfer animations",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<Args>();
            sub.require_subcommand(1);
            CLI::App* fit = sub.add_subcommand("fit", "Register a source template onto a target head; write FIT, FIT.json, FIT.png");
            fit->add_option("--source", a->source, "Source template: the model's neutral face (.ply/.obj/.glb/...)")
                ->required()
                ->check(CLI::ExistingFile);
            fit->add_option("--target", a->target, "Target head: .glb/.gltf/.fbx/.dae/.obj/.ply")->required()->check(CLI::ExistingFile);
            fit->add_option("--target-mesh", a->target_mesh,
                            "Mesh of the target scene, by name or index (default: most morph targets, else largest)");
            fit->add_option("--landmarks", a->landmarks, "JSON list of {name, source, target}: vertex index or [x,y,z]; without source, the name's in the "
                            "template's default set (models/landmarks)")
                ->check(CLI::ExistingFile);
            fit->add_flag("--force", a->force, "Keep the fit even when the target does not look like a head");
            fit->add_flag("--no-cut", a->no_cut, "Keep joined lips as they are (by default the mouth seam is cut along the fitted source's lip line)");
            fit->add_flag("--no-png", a->no_png, "Do not render FIT.png");
            fit->add_option("--out", a->out, "FIT file to write (FIT.json, the report, beside it)")->required();
            CLI::App* apply = sub.add_subcommand("apply", "Move a source animation onto the target of a FIT");
            apply->add_option("--fit", a->fit, "FIT from `retarget fit`")->required()->check(CLI::ExistingFile);
            apply->add_option("--vertices", a->vertices, "Source animation .npy (T, Vs*3), template included")
                ->required()
                ->check(CLI::ExistingFile);
            apply->add_option("--out", a->out,
                              "Target animation: .npy (T, Vt*3) float32, or .glb (the target scene: head animated, "
                              "teeth with the jaw, eyes with the skull)")
                ->required();
            apply->add_option("--scene", a->scene, "A .glb's scene: the fit's target file (default: as the FIT names it)")
                ->check(CLI::ExistingFile);
            apply->add_option("--obj-dir", a->obj_dir, "Also write one OBJ per frame into this folder");
            apply->add_option("--wav", a->wav, "Speech to put beside a .glb")->check(CLI::ExistingFile);
            apply->add_option("--fps", a->fps, "Frame rate of a .glb")->check(CLI::PositiveNumber)->capture_default_str();
            apply->add_option("--preview", a->preview, "PNG of the frame that moves most, front and side");
            return [a, &g, fit, apply]() {
              if (fit->parsed())
                return run_fit(a->source, a->target, a->target_mesh, a->landmarks, a->force, a->no_cut, a->no_png, a->out, g.quiet);
              if (apply->parsed())
                return run_apply(a->fit, a->vertices, a->out, a->scene, a->obj_dir, a->wav, a->preview, a->fps, g.quiet);
              return 1;
            };
          }};
}

}  // namespace codetalker::cli
