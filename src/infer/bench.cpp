#include "codetalker/infer/bench.h"
#include "codetalker/io/config.h"
#include "codetalker/models/wav2vec2.h"
#include "codetalker/train/stage1.h"

#include <torch/cuda.h>
#include <torch/torch.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/progress.h"
#include "codetalker/train/stage2.h"

namespace codetalker::infer {

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void reset_peak_rss() {
  std::ofstream f("/proc/self/clear_refs");
  if (f) f << "5";
}

double peak_rss_mb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return 0;
}

void sync(const torch::Device& d) {
  if (d.is_cuda()) torch::cuda::synchronize();
}

// GFLOP/s of x(m,k)·w(n,k)ᵀ, best of a few repeats; one row runs as the engine runs it (gemv).
double product_rate(int64_t m, int64_t k, int64_t n, const torch::Device& dev) {
  auto x = torch::randn({m, k}, torch::TensorOptions().device(dev)), w = torch::randn({n, k}, x.options());
  auto product = [&] { return m == 1 ? torch::mv(w, x[0]) : torch::mm(x, w.t()); };
  product();
  sync(dev);
  double best = 1e30;
  const int reps = std::max<int64_t>(3, std::min<int64_t>(50, 2000000000 / std::max<int64_t>(1, 2 * m * k * n)));
  for (int r = 0; r < reps; ++r) {
    const double t0 = now_s();
    product();
    sync(dev);
    best = std::min(best, now_s() - t0);
  }
  return 2.0 * static_cast<double>(m * k * n) / best / 1e9;
}

std::string label(const std::string& path) {
  if (path.find("BIWI") != std::string::npos) return "BIWI";
  if (path.find("vocaset") != std::string::npos) return "vocaset";
  return path;
}

void print_row(std::ostream& out, const BenchRow& r) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-8s %-9s %-4s %6.0f %6lld %9.2f %9.2f %8.2f %9.2f %7.3f %9.0f %8.1f\n",
                r.config.c_str(), r.mode.c_str(), r.device.c_str(), r.audio_s, static_cast<long long>(r.frames),
                r.wav2vec2_s, r.loop_s, r.decode_s, r.total_s, r.rtf, r.peak_rss_mb, r.loop_gflops);
  out << buf << std::flush;
}

}  // namespace

Deviation lip_deviation(const torch::Tensor& exact, const torch::Tensor& window, const std::vector<int64_t>& lip) {
  auto d = (exact - window).to(torch::kCPU).to(torch::kDouble).reshape({exact.size(0), -1, 3});
  if (!lip.empty()) d = d.index_select(1, torch::tensor(lip, torch::kLong));
  auto per_frame = std::get<0>(d.pow(2).sum(2).max(1));
  Deviation r;
  r.max_sq = per_frame.max().item<double>();
  r.mean_sq = per_frame.mean().item<double>();
  return r;
}

BenchReport run_bench(const BenchOptions& o, std::ostream& out) {
  if (o.configs.empty()) throw Error("bench: no config");
  torch::NoGradGuard ng;
  BenchReport rep;
  std::vector<torch::Device> devices = {torch::kCPU};
  if (o.gpu && torch::cuda::is_available()) devices.push_back(torch::Device(torch::kCUDA, 0));
  rep.matmul_gflops = product_rate(1024, 1024, 1024, torch::kCPU);
  out << "matrix-product rate (1024x1024 float32, CPU): " << static_cast<int>(rep.matmul_gflops) << " GFLOP/s\n";
  out << "config   mode      dev   audio frames  wav2vec2      loop   decode     total     RTF  peakRSS  loopGF/s\n"
         "                           s            s             s         s        s              MB\n";
  for (const auto& path : o.configs) {
    io::Config cfg = io::Config::load(path);
    register_extra_keys(cfg);
    CodeTalkerConfig mc = codetalker_config_from(cfg, "");
    torch::manual_seed(o.seed);
    CodeTalker model(mc);
    {
      // The released zero initialisation would make every code equal: random instead.
      const double b = 1.0 / std::sqrt(static_cast<double>(mc.feature_dim));
      model->feat_map->weight.uniform_(-b, b);
    }
    model->eval();
    const double fps = dataset_traits(mc).fps;
    for (const auto& dev : devices) {
      model->to(dev);
      const char* dname = dev.is_cuda() ? "cuda" : "cpu";
      double t_prep = now_s();
      const auto weights = EngineWeights::prepare(model);  // once per model and device, as a loaded Animator
      t_prep = now_s() - t_prep;
      out << label(path) << " " << dname << ": engine weights (folded feedback matrix, half copies) " << t_prep << " s\n";
      if (rep.products.empty() || dev.is_cuda()) {
        // The engine's largest products: a stage-I layer over an 8 s prefix, the same over a
        // 32-frame window, and a cross-decoder row.
        const int64_t n8 = static_cast<int64_t>(8 * fps), D = mc.vq.hidden_size, F = mc.feature_dim;
        rep.products.push_back({std::string(dname) + " stage-I qkv " + std::to_string(n8) + "x" + std::to_string(D) +
                                    "x" + std::to_string(3 * D),
                                product_rate(n8, D, 3 * D, dev)});
        rep.products.push_back({std::string(dname) + " stage-I qkv 32x" + std::to_string(D) + "x" + std::to_string(3 * D),
                                product_rate(32, D, 3 * D, dev)});
        rep.products.push_back({std::string(dname) + " cross-decoder 1x" + std::to_string(F) + "x" + std::to_string(3 * F),
                                product_rate(1, F, 3 * F, dev)});
      }
      for (double secs : o.clips) {
        const int64_t samples = static_cast<int64_t>(secs * 16000);
        auto audio = torch::randn({1, samples}, torch::TensorOptions().device(dev));
        auto tmpl = torch::randn({1, mc.vertice_dim}, audio.options()) * 0.1;
        Style style{0, std::nullopt, 1.0};
        double w2v_ref = -1;
        for (Mode m : o.modes) {
          if (m == Mode::Reference && secs > o.reference_max_s) continue;
          if (m == Mode::Exact && secs > o.exact_max_s) continue;
          if (m == Mode::Reference && w2v_ref < 0) {
            sync(dev);
            const double t0 = now_s();
            model->audio_memory(audio, 0, nullptr);
            sync(dev);
            w2v_ref = now_s() - t0;
          }
          reset_peak_rss();
          Progress progress(std::string("bench ") + label(path) + " " + mode_name(m), 0, "frames", o.quiet);
          EngineStats st;
          sync(dev);
          const double t0 = now_s();
          auto res = predict(model, audio, tmpl, style, {m, o.window, true, weights}, nullptr,
                  [&](int64_t done, int64_t total) {
                    progress.set_total(total);
                    progress.update(done);
                  },
                  &st);
          sync(dev);
          const double total = now_s() - t0;
          progress.finish();
          BenchRow r;
          r.config = label(path);
          r.mode = mode_name(m);
          r.device = dname;
          r.audio_s = secs;
          r.frames = st.frames;
          r.total_s = total;
          if (m == Mode::Reference) {
            r.wav2vec2_s = w2v_ref;
            r.loop_s = total - w2v_ref;  // the loop and the final decode
          } else {
            r.wav2vec2_s = st.wav2vec2_s;
            r.loop_s = st.loop_s;
            r.decode_s = st.decode_s;
            r.loop_gflops = st.loop_s > 0 ? st.loop_flops / st.loop_s / 1e9 : 0;
          }
          r.rtf = total / secs;
          r.peak_rss_mb = peak_rss_mb();
          print_row(out, r);
          rep.rows.push_back(r);
          if (m == Mode::Exact)
            for (int64_t w : o.deviation_windows)
              for (Mode am : {Mode::Window, Mode::Cached}) {
                Deviation d = lip_deviation(res, predict(model, audio, tmpl, style, {am, w, true, weights}), {});
                d.mode = mode_name(am);
                d.window = w;
                rep.deviations.push_back({label(path), secs, d});
                char buf[200];
                std::snprintf(buf, sizeof buf,
                              "  deviation %-6s W=%-3lld vs exact: max %.3e  mean %.3e (squared L2, all vertices)\n",
                              d.mode.c_str(), static_cast<long long>(w), d.max_sq, d.mean_sq);
                out << buf << std::flush;
              }
        }
      }
    }
  }
  for (const auto& p : rep.products) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "product %-40s %7.1f GFLOP/s\n", p.first.c_str(), p.second);
    out << buf;
  }
  return rep;
}

std::string bench_json(const BenchReport& r) {
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& x : r.rows)
    rows.push_back({{"config", x.config},
                    {"mode", x.mode},
                    {"device", x.device},
                    {"audio_s", x.audio_s},
                    {"frames", x.frames},
                    {"wav2vec2_s", x.wav2vec2_s},
                    {"loop_s", x.loop_s},
                    {"decode_s", x.decode_s},
                    {"total_s", x.total_s},
                    {"rtf", x.rtf},
                    {"peak_rss_mb", x.peak_rss_mb},
                    {"loop_gflops", x.loop_gflops}});
  nlohmann::json products = nlohmann::json::object();
  for (const auto& p : r.products) products[p.first] = p.second;
  nlohmann::json dev = nlohmann::json::array();
  for (const auto& d : r.deviations)
    dev.push_back({{"config", d.config}, {"audio_s", d.audio_s}, {"mode", d.d.mode}, {"window", d.d.window}, {"max_sq", d.d.max_sq},
                   {"mean_sq", d.d.mean_sq}});
  nlohmann::json j = {{"matmul_gflops_1024", r.matmul_gflops}, {"products_gflops", products}, {"rows", rows},
                      {"window_deviation", dev}};
  return j.dump(1) + "\n";
}

void run_component_bench(const std::vector<std::string>& stage1_configs, const std::vector<double>& w2v_clips,
                         int64_t frames, std::ostream& out) {
  char line[256];
  out << "stage I autoencoder (random weights), clip of " << frames << " frames\n";
  out << "config                          forward_s  fwd_frames/s  train_step_s  train_frames/s  peak_rss_MB\n";
  for (const auto& path : stage1_configs) {
    io::Config cfg = io::Config::load(path);
    register_extra_keys(cfg);
    VQConfig c = vq_config_from(cfg);
    VQAutoEncoder m(c);
    auto x = torch::randn({1, frames, c.in_dim}) * 0.01, t = torch::randn({1, c.in_dim}) * 0.1;
    reset_peak_rss();
    m->eval();
    double fwd = 1e30;
    for (int rep = 0; rep < 2; ++rep) {
      torch::NoGradGuard ng;
      const double t0 = now_s();
      m->forward(x + t.unsqueeze(1), t);
      fwd = std::min(fwd, now_s() - t0);
    }
    m->train();
    auto opt = make_optimizer(cfg, *m);
    Stage1Objective obj{1.0};
    double step = 1e30;
    for (int rep = 0; rep < 2; ++rep) {
      const double t0 = now_s();
      auto loss = obj.loss(m, x + t.unsqueeze(1), t, nullptr);
      opt->zero_grad();
      loss.backward();
      opt->step();
      step = std::min(step, now_s() - t0);
    }
    std::snprintf(line, sizeof line, "%-30s  %9.3f  %12.1f  %12.3f  %14.1f  %11.0f\n", path.c_str(), fwd, frames / fwd,
                  step, frames / step, peak_rss_mb());
    out << line << std::flush;
  }
  out << "\nwav2vec2 base-960h (random weights, eval), ~14 GFLOP per second of audio\n";
  out << "audio_s  seconds  s_per_audio_s  GFLOP/s  peak_rss_MB\n";
  Wav2Vec2Model w(Wav2Vec2Config{});
  w->eval();
  for (double secs : w2v_clips) {
    auto audio = torch::randn({1, static_cast<int64_t>(secs * 16000)});
    reset_peak_rss();
    double best = 1e30;
    for (int rep = 0; rep < 2; ++rep) {
      torch::NoGradGuard ng;
      const double t0 = now_s();
      w->forward(audio, AudioMode::Vocaset);
      best = std::min(best, now_s() - t0);
    }
    std::snprintf(line, sizeof line, "%7.1f  %7.3f  %13.3f  %7.1f  %11.0f\n", secs, best, best / secs,
                  14.0 * secs / best, peak_rss_mb());
    out << line << std::flush;
  }
}

}  // namespace codetalker::infer
