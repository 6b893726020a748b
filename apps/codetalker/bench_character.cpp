#include "bench_character.h"

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>

#include "codetalker/character.h"
#include "codetalker/codetalker.h"
#include "codetalker/data/synth.h"
#include "codetalker/io/mesh.h"
#include "checkout.h"

namespace fs = std::filesystem;

namespace codetalker::cli {

void predict_rig_bench(const std::vector<std::string>& rigs, std::ostream& out, bool quiet) {
  out << "\npredict --rig end to end, in process (the bundled model, an eSpeak sentence)\n";
  if (rigs.empty()) {
    out << "(give --rig-file RIG.glb for these rows)\n";
    return;
  }
  using Clock = std::chrono::steady_clock;
  const auto since = [](Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); };
  const BundledModel b = bundled_model();
  data::synth::Voice voice;
  voice.name = "en+m3";
  const std::vector<float> speech =
      data::synth::synthesize("Speech driven facial animation with a discrete motion prior.", voice).samples;
  const io::Mesh face = io::read_mesh(b.face);
  char line[256];
  std::snprintf(line, sizeof line, "%-28s %7s %7s %9s %8s %9s %8s %8s\n", "rig", "speech", "load_s", "fit_s",
                "cached_s", "predict_s", "solve_s", "total_s");
  out << line;
  for (const std::string& rig : rigs) {
    // A copy in a temporary folder: the first fit is cached beside it, not beside the user's file.
    const fs::path dir = fs::temp_directory_path() / ("codetalker_bench_rig_" + std::to_string(::getpid()));
    fs::create_directories(dir);
    const fs::path copy = dir / fs::path(rig).filename();
    fs::copy_file(rig, copy, fs::copy_options::overwrite_existing);
    character::CharacterOptions co;
    co.rig = copy.string();
    co.quiet = true;
    const auto t_load = Clock::now();
    AnimatorOptions ao;
    ao.config = b.config, ao.checkpoint = b.checkpoint, ao.vqvae = b.vqvae, ao.wav2vec2 = b.wav2vec2;
    Animator model(ao);
    const double load = since(t_load);
    const auto t_fit = Clock::now();
    { const character::Character first(face, b.face, co); }  // computes and caches the fit
    const double fit = since(t_fit);
    const auto t_cached = Clock::now();
    const character::Character c(face, b.face, co);
    const double cached = since(t_cached);
    const auto t_predict = Clock::now();
    const Animation a = model.animate(speech, face.vertices, {model.conditions().front()});
    const double predict = since(t_predict);
    const auto t_solve = Clock::now();
    const rig::Solution w = c.weights(a.vertices.data(), a.frames, a.vertex_dim);
    const double solve = since(t_solve);
    std::error_code ec;
    fs::remove_all(dir, ec);
    std::snprintf(line, sizeof line, "%-28s %6.1fs %7.2f %9.2f %8.2f %9.2f %8.3f %8.2f\n",
                  (fs::path(rig).filename().string() + " " + c.target_mesh()).substr(0, 28).c_str(),
                  double(speech.size()) / 16000.0, load, fit, cached, predict, solve, load + cached + predict + solve);
    out << line;
    if (!quiet)
      std::fprintf(stderr, "bench: %s: %lld frames, residual %.1f %% of the motion\n", rig.c_str(),
                   static_cast<long long>(w.num_frames), w.report.residual_percent);
  }
  out << "(total: a run whose fit is cached; the first run adds fit_s - cached_s)\n";
}

}  // namespace codetalker::cli
