#include <chrono>
#include <cstdio>
#include <filesystem>

#include "codetalker/character.h"
#include "codetalker/codetalker.h"
#include "codetalker/export/gltf_scene.h"
#include "codetalker/export/character.h"
#include "codetalker/io/config.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/io/scene.h"
#include "codetalker/progress.h"
#include "codetalker/render/animation.h"
#include "codetalker/rig/weights_file.h"
#include "codetalker/runtime.h"
#include "character_args.h"
#include "command.h"
#include "glb_output.h"
#include "precision_args.h"
#include "template_args.h"

namespace fs = std::filesystem;

namespace codetalker::cli {

namespace {

struct PredictArgs {
  std::string config, checkpoint, vqvae, wav2vec2, wav, condition, condition2, out, obj_dir, mesh, render, glb;
  std::string retarget, retarget_mesh, vertices_out;  // a user's character: a head, or a rig
  CharacterArgs rig;
  double style_weight = 1.0;
  std::string mode = "exact";
  int64_t window = 32;
  double temperature = 0, top_p = 1;
  uint64_t seed = 0;
  bool timings = false;
  TemplateArgs face;
  PrecisionArgs precision{false};  // one clip per process: the bf16 copies' load cost is not repaid
  std::vector<std::string> overrides;
};

// demo.yaml keys (the original demo.py) fill in what the flags leave out.
void apply_demo_keys(PredictArgs& a, const io::Config& cfg) {
  auto take = [&](std::string& field, const char* key) {
    if (field.empty() && cfg.has(key) && !cfg.is_null(key)) field = cfg.get_string(key);
  };
  take(a.checkpoint, "model_path");
  take(a.wav, "demo_wav_path");
  take(a.condition, "condition");
  if (!a.face.given() && cfg.has("subject") && !cfg.is_null("subject")) {
    a.face.templates = (fs::path(cfg.get_string("data_root")) / cfg.get_string("template_file", "templates.pkl")).string();
    a.face.subject = cfg.get_string("subject");
  }
  if (a.out.empty() && cfg.has("demo_npy_save_folder") && !cfg.is_null("demo_npy_save_folder") && !a.wav.empty())
    a.out = (fs::path(cfg.get_string("demo_npy_save_folder")) / (fs::path(a.wav).stem().string() + ".npy")).string();
}

// The character's frames (a retargeted head, or the rig posed by its weights): what --glb,
// --render and --obj-dir show with a character.
struct CharacterFrames {
  std::vector<float> base, frames;  // Vt*3, T*Vt*3
  std::vector<int32_t> faces;
  std::string name;
};

CharacterFrames character_frames(const character::Character& c, const Animation& res, const rig::Solution* weights) {
  CharacterFrames out;
  out.name = c.target_path();
  if (weights) {
    const rig::Rig& r = c.rig();
    out.base = r.shapes().base;
    out.faces = r.shapes().triangles;
    for (int64_t t = 0; t < weights->num_frames; ++t) {
      const std::vector<float> pose = r.pose(weights->frame(t));
      out.frames.insert(out.frames.end(), pose.begin(), pose.end());
    }
  } else {
    out.base = c.retarget().fit().target_rest;
    out.faces = c.target_triangles();
    out.frames = c.vertices(res.vertices.data(), res.frames, res.vertex_dim, "the predicted animation");
  }
  return out;
}

}  // namespace

Command predict_command() {
  return {"predict", "Animate a face from a speech clip with a trained stage-II model",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<PredictArgs>();
            sub.add_option("--config", a->config, "Stage-II or demo config")->required()->check(CLI::ExistingFile);
            sub.add_option("--checkpoint", a->checkpoint, "Stage-II checkpoint (default: the config's model_path)");
            sub.add_option("--vqvae", a->vqvae, "Stage-I checkpoint (default: vqvae_pretrained_path)");
            sub.add_option("--wav2vec2", a->wav2vec2, "Hugging Face wav2vec2 folder (architecture only)");
            sub.add_option("--wav", a->wav, "Speech clip (WAV, FLAC, MP3, OGG, M4A, Opus, or a video's audio track)");
            a->face.add_to(sub);
            sub.add_option("--condition", a->condition, "Speaking style: a training subject");
            sub.add_option("--condition2", a->condition2, "Second style for interpolation");
            sub.add_option("--style-weight", a->style_weight, "W in W*e(condition) + (1-W)*e(condition2)")
                ->check(CLI::Range(0.0, 1.0));
            sub.add_option("--mode", a->mode,
                           "Engine: exact (released outputs, fast), window (stage-I window, linear time), "
                           "cached (window with each frame decoded once: constant work per frame, fastest) or "
                           "reference (the released algorithm as written, slow). Decoder ce: exact and reference both run its "
                           "KV-cached decoding; window and cached are errors")
                ->check(CLI::IsMember({"exact", "window", "cached", "reference"}))
                ->capture_default_str();
            sub.add_option("--window", a->window, "Window/cached modes: stage-I frames seen inside the loop")
                ->check(CLI::PositiveNumber)
                ->capture_default_str();
            sub.add_option("--temperature", a->temperature,
                           "Decoder ce: sample codes from softmax(logits/T) (0 = greedy)")
                ->check(CLI::NonNegativeNumber)
                ->capture_default_str();
            sub.add_option("--top-p", a->top_p, "Decoder ce sampling: keep the smallest set of codes with mass >= P")
                ->check(CLI::Range(0.0, 1.0))
                ->capture_default_str();
            sub.add_option("--seed", a->seed, "Decoder ce sampling: random seed")->capture_default_str();
            sub.add_option("--out", a->out,
                           "Animation .npy (T, V*3) float32; with --retarget the target's (T, Vt*3); with --rig the "
                           "weights: .json (rig names, ARKit map), .csv (Live Link Face) or .glb (the rig scene animated by them, the speech "
                           "beside it)");
            sub.add_option("--obj-dir", a->obj_dir, "Also write one OBJ per frame");
            sub.add_option("--mesh", a->mesh, "Mesh whose faces --obj-dir/--render/--glb use (default: --template)");
            sub.add_option("--render", a->render, "Also render a video with the speech (.mp4)");
            sub.add_option("--glb", a->glb,
                           "Also write glTF 2.0 (.glb): morph targets + animation, the speech copied beside it");
            auto* retarget = sub.add_option("--retarget", a->retarget,
                           "Animate your head instead: a mesh/scene (.glb/.gltf/.fbx/.obj/.ply; the fit of the template "
                           "onto it is computed once and cached beside it) or a FIT from `retarget fit`")
                ->check(CLI::ExistingFile);
            sub.add_option("--retarget-mesh", a->retarget_mesh,
                           "Mesh of the --retarget scene, by name or index (default: most morph targets, else largest)");
            a->rig.add_to(sub, "--rig",
                          "Drive a blendshape rig (.glb/.gltf/.fbx/...): predict, retarget onto its mesh, solve its "
                          "weights per frame into --out")
                ->excludes(retarget);
            sub.add_option("--vertices-out", a->vertices_out,
                           "With --retarget/--rig: also the model's own animation .npy (T, V*3)");
            a->precision.add_to(sub);
            sub.add_flag("--timings", a->timings,
                         "Print to stderr: timings: load X s (models, derived weights), predict Y s (speech file and "
                         "inference), write Z s, peak RSS M MB");
            sub.add_option("overrides", a->overrides, "KEY VALUE config overrides");
            return [a, &g]() {
              io::Config cfg = io::Config::load(a->config);
              apply_demo_keys(*a, cfg);
              if (a->checkpoint.empty()) throw Error("no stage-II checkpoint: --checkpoint or model_path in the config");
              if (a->wav.empty()) throw Error("no speech clip: --wav or demo_wav_path in the config");
              if (a->condition.empty()) throw Error("no style: --condition SUBJECT or condition in the config");
              if (a->out.empty()) throw Error("no output: --out FILE.npy");
              const bool with_character = !a->retarget.empty() || a->rig.given();
              if (!a->vertices_out.empty() && !with_character)
                throw Error("--vertices-out is for --retarget/--rig (without them --out is the model's animation)");
              // With a rig, --out's extension names the weights' format (another is refused before any work).
              const bool weights_glb = a->rig.given() && rig::weights_format(a->out) == rig::WeightsFormat::Glb;
              // Every output staged before any work (a path that cannot be written fails now) and
              // committed together at the end: a failure on the way leaves none of them.
              io::OutputSet outputs;
              const std::string out = outputs.stage(a->out);
              const std::string vertices_out = a->vertices_out.empty() ? "" : outputs.stage(a->vertices_out);
              const std::string glb = a->glb.empty() ? "" : outputs.stage(a->glb);
              const std::string render = a->render.empty() ? "" : outputs.stage(a->render);
              const std::string obj_dir = a->obj_dir.empty() ? "" : outputs.stage(a->obj_dir);
              std::vector<int32_t> faces;
              if (with_character || !a->obj_dir.empty() || !a->render.empty() || !a->glb.empty()) {
                faces = a->mesh.empty() ? a->face.faces() : io::read_mesh(a->mesh).faces;
                if (faces.empty())
                  throw Error(with_character ? "--retarget/--rig fit the template's surface: give --mesh FILE.ply (or a mesh --template)"
                                             : "--obj-dir/--render/--glb need faces: give --mesh FILE.ply (or a mesh --template)");
              }
              const std::string source_name = !a->mesh.empty() ? a->mesh : !a->face.file.empty() ? a->face.file : a->face.templates;
              AnimatorOptions ao{a->config, a->checkpoint, a->vqvae, a->wav2vec2, a->overrides};
              ao.mode = parse_engine_mode(a->mode);
              ao.window = a->window;
              ao.temperature = a->temperature;
              ao.top_p = a->top_p;
              ao.seed = a->seed;
              a->precision.apply(ao);
              const auto t_load = std::chrono::steady_clock::now();
              Animator anim(ao);
              std::unique_ptr<character::Character> target;
              if (with_character) {  // before the speech: a fit that fails (not a head) costs no inference
                character::CharacterOptions co = a->rig.options(g.quiet);
                co.target = a->retarget;
                co.target_mesh = a->retarget_mesh;
                const std::vector<float> rest = a->face.load(anim.vertex_dim() / 3);
                target = std::make_unique<character::Character>(io::Mesh{rest, faces}, source_name, co);
              }
              const auto t_predict = std::chrono::steady_clock::now();
              Progress progress("predict", 0, "frames", g.quiet);
              auto tmpl = a->face.load(anim.vertex_dim() / 3);
              Animation res = anim.animate_file(a->wav, tmpl, {a->condition, a->condition2, a->style_weight},
                                                [&](int64_t done, int64_t total) {
                                                  progress.set_total(total);
                                                  progress.update(done);
                                                  return true;
                                                });
              progress.finish();
              const auto t_write = std::chrono::steady_clock::now();
              // What --glb/--render/--obj-dir show: the model's face, or the character.
              std::vector<float> shown_base = tmpl;
              const std::vector<float>* shown = &res.vertices;
              std::vector<int32_t> shown_faces = faces;
              std::string shown_name = source_name;
              CharacterFrames character;
              std::unique_ptr<rig::Solution> weights;
              exporter::SceneGlbStats rig_glb_stats;
              if (!target) {
                io::write_npy(out, io::Array::from_floats(res.vertices, {res.frames, res.vertex_dim}));
              } else {
                if (!vertices_out.empty())
                  io::write_npy(vertices_out, io::Array::from_floats(res.vertices, {res.frames, res.vertex_dim}));
                if (target->has_rig()) {
                  weights = std::make_unique<rig::Solution>(
                      target->weights(res.vertices.data(), res.frames, res.vertex_dim, "the predicted animation"));
                  if (weights_glb) {  // the rig scene animated by its weights, the speech beside it
                    const io::Scene scene = io::read_scene(a->rig.rig);
                    exporter::SceneGlbInput in = exporter::rig_scene_input(
                        scene, io::pick_scene_mesh(scene, target->target_mesh()), weights->names, weights->weights.data(),
                        weights->num_frames, res.fps);
                    in.frames_name = "the predicted animation";
                    rig_glb_stats = exporter::write_scene_glb(in, out, a->wav);
                  } else {
                    rig::write_weights(out, *weights, res.fps);
                  }
                }
                if (!target->has_rig() || !glb.empty() || !render.empty() || !obj_dir.empty())
                  character = character_frames(*target, res, weights.get());
                if (!target->has_rig())
                  io::write_npy(out, io::Array::from_floats(character.frames, {res.frames, 3 * target->target_vertices()}));
                shown_base = character.base, shown = &character.frames, shown_faces = character.faces;
                shown_name = character.name;
              }
              const int64_t shown_vertices = static_cast<int64_t>(shown_base.size() / 3);
              exporter::GlbStats glb_stats;
              if (!glb.empty()) {
                exporter::GlbInput in = glb_input(res, shown_base, shown_faces, a->out, shown_name);
                in.frames = shown->data();
                in.frame_floats = 3 * shown_vertices;
                glb_stats = write_glb_file(in, glb, a->wav);
              }
              if (!render.empty()) {
                auto d = render::parse_dataset(anim.dataset());
                render::render_video(shown_faces, shown_vertices, shown->data(), res.frames, d, a->wav, render, g.quiet);
              }
              if (!obj_dir.empty()) {
                fs::create_directories(obj_dir);
                for (int64_t t = 0; t < res.frames; ++t) {
                  char name[32];
                  std::snprintf(name, sizeof name, "frame_%05lld.obj", static_cast<long long>(t));
                  io::write_obj_vertices((fs::path(obj_dir) / name).string(), shown->data() + t * 3 * shown_vertices,
                                         shown_vertices, shown_faces);
                }
              }
              outputs.commit();
              if (!glb.empty() && !g.quiet) print_glb_written(glb_stats, a->glb, a->wav);
              if (!render.empty() && !g.quiet) std::fprintf(stderr, "wrote %s\n", a->render.c_str());
              if (a->timings) {
                auto secs = [](auto d) { return std::chrono::duration<double>(d).count(); };
                std::fprintf(stderr, "timings: load %.3f s, predict %.3f s, write %.3f s, peak RSS %.0f MB\n",
                             secs(t_predict - t_load), secs(t_write - t_predict),
                             secs(std::chrono::steady_clock::now() - t_write), peak_rss_mb());
              }
              if (!g.quiet && weights_glb) std::fprintf(stderr, "%s\n", exporter::describe(rig_glb_stats, a->out).c_str());
              if (!g.quiet && weights)
                std::fprintf(stderr, "wrote %s: %lld frames at %.0f fps, %lld weights of %s mesh %s (residual %.2f %% of the motion)\n",
                             a->out.c_str(), static_cast<long long>(res.frames), res.fps,
                             static_cast<long long>(weights->names.size()), a->rig.rig.c_str(), target->target_mesh().c_str(),
                             weights->report.residual_percent);
              else if (!g.quiet)
                std::fprintf(stderr, "wrote %s: %lld frames at %.0f fps (%lld vertices%s)\n", a->out.c_str(),
                             static_cast<long long>(res.frames), res.fps, static_cast<long long>(shown_vertices),
                             target ? (" of " + target->target_path()).c_str() : "");
              if (!g.quiet && !vertices_out.empty())
                std::fprintf(stderr, "wrote %s: the model's own animation (%lld vertices)\n", a->vertices_out.c_str(),
                             static_cast<long long>(res.vertex_dim / 3));
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
