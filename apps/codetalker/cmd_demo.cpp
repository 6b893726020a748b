#include <cmath>
#include <cstdio>
#include <filesystem>

#include "codetalker/character.h"
#include "codetalker/codetalker.h"
#include "codetalker/data/synth.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/progress.h"
#include "codetalker/render/animation.h"
#include "codetalker/rig/weights_file.h"
#include "character_args.h"
#include "checkout.h"
#include "command.h"
#include "glb_output.h"

namespace fs = std::filesystem;

namespace codetalker::cli {

Command demo_command() {
  struct Args {
    std::string wav, text = "Speech driven facial animation with a discrete motion prior.", voice = "en+m3",
                out = "demo", condition = "SynthFace_01", styles, frames_dir;
    CharacterArgs character;
    bool no_video = false;
  };
  return {"demo", "Animate the bundled face with the bundled model (synthetic speech, or --wav yours)",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<Args>();
            sub.add_option("--wav", a->wav, "Your speech clip (WAV, FLAC, MP3, OGG, M4A, Opus, or a video's audio track) instead of eSpeak")
                ->check(CLI::ExistingFile);
            sub.add_option("--text", a->text, "Sentence to synthesise with eSpeak NG when no --wav is given");
            sub.add_option("--voice", a->voice, "eSpeak NG voice for --text (e.g. en+f3, en-us+m3)");
            sub.add_option("--condition", a->condition, "Speaking style: one of the bundled model's training subjects");
            sub.add_option("--styles", a->styles,
                           "Several speaking styles of the same clip side by side, comma-separated "
                           "(e.g. SynthFace_01,SynthFace_04); the first is written as out.npy/out.glb")
                ->excludes(sub.get_option("--condition"));
            sub.add_option("--out", a->out,
                           "Output folder: out.npy, out.glb, out.mp4 (unless --no-video), the speech beside out.glb "
                           "(speech.wav from eSpeak, or with --wav a copy out.<ext>), out_<style>.npy for each "
                           "--styles style after the first");
            sub.add_flag("--no-video", a->no_video, "Skip rendering the MP4s");
            a->character.add_to(sub, "--character",
                                "Also drive your blendshape rig (.glb/.gltf/.fbx/...): the clip retargeted onto its mesh and "
                                "solved into its weights (out/character.json), the whole scene rendered to out/character.mp4");
            sub.add_option("--frames-dir", a->frames_dir, "Also write the video's frames as PNGs (frame_000000.png ...; with --character its video's in DIR/character/)");
            return [a, &g]() {
              const BundledModel bundled = bundled_model();
              data::synth::Voice voice;
              voice.name = a->voice;
              if (a->wav.empty()) data::synth::check_voice(voice);
              // The output folder (and --frames-dir) staged: written in full, then put in place; a
              // failure on the way leaves neither.
              io::OutputSet outputs;
              const fs::path out(a->out), staged(outputs.stage(a->out));
              const std::string frames_dir = a->frames_dir.empty() ? "" : outputs.stage(a->frames_dir);
              fs::create_directories(staged);
              std::vector<float> speech;
              std::string wav = a->wav;
              if (wav.empty()) {
                speech = data::synth::synthesize(a->text, voice).samples;
                wav = (staged / "speech.wav").string();
                io::write_wav(wav, speech, 16000);
              } else {
                speech = io::load_speech_16k(wav).samples;
              }
              AnimatorOptions ao;
              ao.config = bundled.config;
              ao.checkpoint = bundled.checkpoint;
              ao.vqvae = bundled.vqvae;
              ao.wav2vec2 = bundled.wav2vec2;
              Animator anim(ao);
              io::Mesh face = io::read_mesh(bundled.face);
              std::unique_ptr<character::Character> rig_character;
              if (a->character.given())  // before the speech: a rig that cannot be used costs no inference
                rig_character = std::make_unique<character::Character>(face, bundled.face, a->character.options(g.quiet));
              std::vector<std::string> styles;
              for (size_t p = 0; !a->styles.empty() && p <= a->styles.size();) {
                const size_t q = std::min(a->styles.find(',', p), a->styles.size());
                if (q > p) styles.push_back(a->styles.substr(p, q - p));
                p = q + 1;
              }
              if (styles.empty()) styles.push_back(a->condition);
              std::vector<Animation> results;
              for (const std::string& style : styles) {
                Progress progress("animate " + style, 0, "frames", g.quiet);
                results.push_back(anim.animate(speech, face.vertices, {style, "", 1.0}, [&](int64_t d, int64_t t) {
                  progress.set_total(t);
                  progress.update(d);
                  return true;
                }));
                progress.finish();
              }
              const Animation& res = results.front();
              const std::string npy = (out / "out.npy").string(), mp4 = (out / "out.mp4").string();
              io::write_npy((staged / "out.npy").string(), io::Array::from_floats(res.vertices, {res.frames, res.vertex_dim}));
              // The glTF scene: speech.wav is already beside it; a --wav clip is copied as out.<ext>.
              exporter::GlbInput glb =
                  glb_input(res, face.vertices, face.faces, npy, bundled.face);
              if (a->wav.empty()) glb.audio_uri = "speech.wav";
              const std::string glb_path = (out / "out.glb").string();
              const exporter::GlbStats gs = write_glb_file(glb, (staged / "out.glb").string(), a->wav);
              for (size_t i = 1; i < results.size(); ++i)
                io::write_npy((staged / ("out_" + styles[i] + ".npy")).string(),
                              io::Array::from_floats(results[i].vertices, {results[i].frames, results[i].vertex_dim}));
              if (!a->no_video) {
                render::DemoVideo dv;
                dv.faces = face.faces;
                dv.num_vertices = face.num_vertices();
                for (size_t i = 0; i < results.size(); ++i)
                  dv.clips.push_back({results[i].vertices.data(), results[i].frames, "speaking style " + styles[i]});
                dv.wav = wav;
                dv.video_path = (staged / "out.mp4").string();
                dv.frames_dir = frames_dir;
                dv.fps = static_cast<int>(std::lround(res.fps));
                dv.quiet = g.quiet;
                render::render_demo_video(dv);
              }
              rig::Solution weights;
              if (rig_character) {
                weights = rig_character->weights(res.vertices.data(), res.frames, res.vertex_dim, "the demo's animation");
                rig::write_weights((staged / "character.json").string(), weights, res.fps);
                if (!a->no_video) {
                  std::vector<float> posed;
                  for (int64_t t = 0; t < weights.num_frames; ++t) {
                    const std::vector<float> p = rig_character->rig().pose(weights.frame(t));
                    posed.insert(posed.end(), p.begin(), p.end());
                  }
                  const character::SceneAnimation scene = character::scene_animation(*rig_character, posed.data(), res.frames);
                  render::DemoVideo cv;
                  cv.faces = scene.triangles;
                  cv.num_vertices = scene.num_vertices;
                  cv.clips.push_back({scene.frames.data(), scene.num_frames, fs::path(a->character.rig).filename().string()});
                  cv.wav = wav;
                  cv.video_path = (staged / "character.mp4").string();
                  if (!frames_dir.empty()) cv.frames_dir = (fs::path(frames_dir) / "character").string();
                  cv.fps = static_cast<int>(std::lround(res.fps));
                  cv.quiet = g.quiet;
                  render::render_demo_video(cv);
                }
              }
              outputs.commit();
              std::printf("animated %.1f s of speech: %lld frames at %.0f fps\n", speech.size() / 16000.0,
                          static_cast<long long>(res.frames), res.fps);
              std::printf("  vertices: %s  (T, V*3) float32\n", npy.c_str());
              std::printf("  glTF:     %s  (%lld morph targets, max vertex error %.2g of the face size, %.2f MB, "
                          "exported in %.2f s)\n",
                          glb_path.c_str(), static_cast<long long>(gs.targets), gs.max_error_relative(),
                          double(gs.bytes) / 1e6, gs.seconds);
              if (!a->no_video)
                std::printf("  video:    %s  (H.264 + AAC, %zu x 800x800, the head turning between three-quarter views)\n",
                            mp4.c_str(), results.size());
              if (rig_character) {
                std::printf("  rig:      %s  (%lld weights of %s mesh %s, residual %.1f %% of the motion)\n",
                            (out / "character.json").string().c_str(), static_cast<long long>(weights.names.size()),
                            a->character.rig.c_str(), rig_character->target_mesh().c_str(), weights.report.residual_percent);
                if (!a->no_video)
                  std::printf("  video:    %s  (the rig posed by its weights, the whole scene)\n",
                              (out / "character.mp4").string().c_str());
              }
              std::printf("animate your own speech:  codetalker demo --wav my.wav\n"
                          "the bundled model is trained on synthetic speech and faces (see models/README.md);\n"
                          "for VOCASET/BIWI checkpoints use `codetalker predict` (README.md).\n");
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
