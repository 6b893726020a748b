#include <malloc.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>

#include "codetalker/character.h"
#include "codetalker/codetalker.h"
#include "codetalker/io/error.h"
#include "codetalker/serve/animation_server.h"
#include "character_args.h"
#include "checkout.h"
#include "command.h"
#include "precision_args.h"
#include "serve_until_signal.h"
#include "template_args.h"

namespace codetalker::cli {

namespace {

struct ServeArgs {
  std::string config, checkpoint, vqvae, wav2vec2, mode = "exact", access_log = "-";
  CharacterArgs rig;
  std::vector<std::string> overrides;
  TemplateArgs face;
  PrecisionArgs precision;
  serve::AnimationServerOptions server;
  double max_body_mb = 20;
};

}  // namespace

Command serve_command() {
  return {"serve", "HTTP animation server: speech in, animation out (npy/json/glb/mp4), streaming, web viewer",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<ServeArgs>();
            sub.add_option("--config", a->config, "Stage-II config (default: the bundled model's)")->check(CLI::ExistingFile);
            sub.add_option("overrides", a->overrides, "KEY VALUE pairs overriding config keys");
            sub.add_option("--checkpoint", a->checkpoint, "Stage-II checkpoint (default: the config's model_path)");
            sub.add_option("--vqvae", a->vqvae, "Stage-I checkpoint (default: vqvae_pretrained_path)");
            sub.add_option("--wav2vec2", a->wav2vec2, "Hugging Face wav2vec2 folder (architecture only)");
            a->face.add_to(sub);
            a->precision.add_to(sub);
            sub.add_option("--mode", a->mode, "Default engine mode (a request may ask for another with mode=)")
                ->check(CLI::IsMember({"exact", "cached", "window", "reference"}))
                ->capture_default_str();
            a->rig.add_to(sub, "--rig",
                          "A blendshape rig (.glb/.gltf/.fbx/...) to drive: format=arkit answers its weights (/v1/animate "
                          "and streams)");
            sub.add_option("--host", a->server.host, "Address to listen on")->capture_default_str();
            sub.add_option("--port", a->server.port, "Port (0 = any free port; the first stdout line says which)")
                ->check(CLI::Range(0, 65535))
                ->capture_default_str();
            sub.add_option("--workers", a->server.workers, "Animations computed at once")
                ->check(CLI::Range(1, 64))
                ->capture_default_str();
            sub.add_option("--queue", a->server.queue, "Animations waiting for a worker; beyond: 429")
                ->check(CLI::Range(0, 1024))
                ->capture_default_str();
            sub.add_option("--max-body", a->max_body_mb, "Largest request body (MB); beyond: 413")
                ->check(CLI::Range(0.001, 2048.0))
                ->capture_default_str();
            sub.add_option("--max-seconds", a->server.max_seconds, "Longest speech per request or stream (s); beyond: 413")
                ->check(CLI::Range(0.1, 7200.0))
                ->capture_default_str();
            sub.add_option("--max-streams", a->server.max_streams, "Open streaming sessions; beyond: 429")
                ->check(CLI::Range(0, 1024))
                ->capture_default_str();
            sub.add_option("--max-connections", a->server.max_connections,
                           "Open connections in all (also the listen backlog); beyond: 503")
                ->check(CLI::Range(1, 65536))
                ->capture_default_str();
            sub.add_option("--max-per-address", a->server.max_per_address, "Open connections from one client address")
                ->check(CLI::Range(1, 65536))
                ->capture_default_str();
            sub.add_option("--allow-host", a->server.allowed_hosts,
                           "A Host name to accept besides IP addresses and localhost (repeatable; behind a proxy or DNS name)");
            sub.add_option("--access-log", a->access_log, "JSON-lines access log: '-' = stderr (off with -q), or a file (appended)")
                ->capture_default_str();
            return [a, &g]() {
              // glibc gives every thread that allocates its own malloc arena, and an arena keeps its
              // peak: the pool's workers and each mp4 render's writer and encoder threads grew RSS
              // 391 -> 1,673 MB over 33 mp4 requests; 420 -> 637 MB with two arenas (docs/SERVING.md).
              mallopt(M_ARENA_MAX, 2);
              AnimatorOptions ao;
              Face face;
              if (a->config.empty()) {
                if (!a->checkpoint.empty() || !a->vqvae.empty())
                  throw Error("serve: --checkpoint/--vqvae need the --config they were trained with");
                const BundledModel b = bundled_model();
                ao.config = b.config;
                ao.checkpoint = b.checkpoint;
                ao.vqvae = b.vqvae;
                ao.wav2vec2 = b.wav2vec2;
                if (!a->face.given()) face = load_face(b.face);
                a->server.model_name = "the bundled synthetic demo model (eSpeak voices, a generated head: not real faces)";
              } else {
                ao.config = a->config;
                ao.checkpoint = a->checkpoint;
                ao.vqvae = a->vqvae;
                ao.wav2vec2 = a->wav2vec2;
                a->server.model_name = std::filesystem::path(a->checkpoint.empty() ? a->config : a->checkpoint).filename().string();
                if (!a->face.given())
                  throw Error("serve: give the neutral face to animate: --template FILE or --templates T.pkl --subject S");
              }
              if (a->face.given()) face = Face{a->face.load(), a->face.faces()};
              ao.overrides = a->overrides;
              ao.mode = parse_engine_mode(a->mode);
              ao.threads = g.threads;
              a->precision.apply(ao);
              Animator model(ao);

              std::shared_ptr<std::ostream> log_file;
              auto log_mutex = std::make_shared<std::mutex>();
              if (a->access_log != "-") {
                log_file = std::make_shared<std::ofstream>(a->access_log, std::ios::app);
                if (!*log_file) throw Error("serve: cannot open the access log " + a->access_log);
              }
              if (log_file || !g.quiet)
                a->server.log = [log_file, log_mutex](const std::string& line) {
                  std::lock_guard<std::mutex> lock(*log_mutex);
                  std::ostream& out = log_file ? *log_file : std::cerr;
                  out << line << '\n';
                  out.flush();
                };
              a->server.max_body = static_cast<size_t>(a->max_body_mb * 1024 * 1024);
              if (const std::filesystem::path root = checkout_root_with("models/landmarks"); !root.empty())
                a->server.landmarks_dir = (root / "models/landmarks").string();
              if (a->rig.given()) {
                if (face.faces.empty())
                  throw Error("serve --rig: the face must be a mesh with triangles (.ply/.obj --template) to fit onto the rig");
                const std::string face_name = a->face.file.empty() ? (a->face.templates.empty() ? "the bundled face" : a->face.templates)
                                                                   : a->face.file;
                a->server.character =
                    std::make_shared<const character::Character>(io::Mesh{face.vertices, face.faces}, face_name,
                                                                 a->rig.options(g.quiet));
              }
              serve::AnimationServer server(model, face, a->server);
              const int port = server.bind();
              // The first stdout line: what scripts (and the tests) read for the port.
              std::cout << "listening on http://" << a->server.host << ":" << port << "/" << std::endl;
              if (!g.quiet && a->server.character)
                std::cerr << "serve: rig " << a->rig.rig << " mesh " << a->server.character->target_mesh() << ", "
                          << a->server.character->rig().num_targets() << " targets (format=arkit)\n";
              if (!g.quiet)
                std::cerr << "serve: " << model.dataset() << ", " << model.vertex_dim() / 3 << " vertices at "
                          << model.fps() << " fps, " << model.conditions().size() << " conditions, "
                          << a->server.workers << " worker(s) + " << a->server.queue << " queued (Ctrl-C to stop)\n";
              serve_until_signal(server);
              if (!g.quiet) std::cerr << "serve: stopped\n";
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
