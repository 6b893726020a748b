#include "codetalker/infer/bench.h"
#include "codetalker/io/config.h"
#include "codetalker/models/wav2vec2.h"
#include "codetalker/train/stage1.h"

#include <torch/cuda.h>
#include <torch/torch.h>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/load.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/progress.h"
#include "codetalker/runtime.h"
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
  const std::string folder = std::filesystem::path(path).parent_path().filename().string();  // config/<name>/…
  return folder.empty() ? std::filesystem::path(path).stem().string() : folder;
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

CodeTalker random_model(const std::string& config, uint64_t seed) {
  torch::NoGradGuard ng;
  io::Config cfg = io::Config::load(config);
  register_extra_keys(cfg);
  // The wav2vec2 architecture as `predict` resolves it (the config's folder when it exists, else
  // the built-in base-960h), so the saved checkpoints load there.
  const std::string w2v = cfg.get_string("wav2vec2model_path", "");
  CodeTalkerConfig mc = codetalker_config_from(cfg, std::filesystem::is_directory(w2v) ? w2v : std::string());
  torch::manual_seed(seed);
  CodeTalker model(mc);
  // The released zero initialisation would make every code equal: random instead.
  const double b = 1.0 / std::sqrt(static_cast<double>(mc.feature_dim));
  model->feat_map->weight.uniform_(-b, b);
  model->eval();
  return model;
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
    CodeTalker model = random_model(path, o.seed);
    const CodeTalkerConfig& mc = model->config();
    const double fps = dataset_traits(mc).fps;
    for (const auto& dev : devices) {
      model->to(dev);
      const char* dname = dev.is_cuda() ? "cuda" : "cpu";
      double t_prep = now_s();
      EngineOptions cached_copies;
      cached_copies.bf16_products = o.bf16;
      cached_copies.int8_weights = o.int8;
      const auto weights = EngineWeights::prepare(model, true, cached_copies);  // once per model and device, as a loaded Animator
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
          EngineOptions eo{m, o.window, true, weights};
          eo.bf16_products = o.bf16;
          eo.int8_weights = o.int8;
          auto res = predict(model, audio, tmpl, style, eo, nullptr,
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
                EngineOptions dev_opts{am, w, true, weights};
                dev_opts.bf16_products = o.bf16;
                dev_opts.int8_weights = o.int8;
                Deviation d = lip_deviation(res, predict(model, audio, tmpl, style, dev_opts), {});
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
    Stage1Objective obj;  // quant_loss_weight 1, no Laplacian term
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

// ---------------------------------------------------------------- whole process

namespace {

namespace fs = std::filesystem;

uint64_t file_bytes(const std::string& p) { return static_cast<uint64_t>(fs::file_size(p)); }

// Reads a file once so that the timed runs start from a warm page cache.
void warm_page_cache(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  std::vector<char> buf(1 << 20);
  while (f.read(buf.data(), static_cast<std::streamsize>(buf.size())) || f.gcount() > 0) {
  }
}

struct ChildResult {
  double wall_s = 0, peak_rss_mb = 0;
  std::string log;
};

// Runs argv[0] with the arguments, stdout and stderr into `log_path`; throws when it fails.
// fork + exec, not posix_spawn: a vfork-style child shares our address space until exec, and
// Linux then counts our own peak RSS (e.g. a random model built just before) into the child's
// ru_maxrss; a forked child starts from our current RSS only.
ChildResult run_child(const std::vector<std::string>& argv, const std::string& log_path) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int log = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (log < 0) throw Error("bench: cannot write " + log_path + ": " + std::strerror(errno));
  const double t0 = now_s();
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(log);
    throw Error(std::string("bench: fork failed: ") + std::strerror(errno));
  }
  if (pid == 0) {
    ::dup2(log, 1);
    ::dup2(log, 2);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  ::close(log);
  int status = 0;
  struct rusage ru {};
  while (::wait4(pid, &status, 0, &ru) < 0)
    if (errno != EINTR) throw Error(std::string("bench: wait4 failed: ") + std::strerror(errno));
  ChildResult r;
  r.wall_s = now_s() - t0;
  r.peak_rss_mb = static_cast<double>(ru.ru_maxrss) / 1024.0;  // kilobytes on Linux
  std::ifstream f(log_path);
  std::stringstream ss;
  ss << f.rdbuf();
  r.log = ss.str();
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
    throw Error("bench: " + argv[0] + " failed (see " + log_path + "):\n" + r.log.substr(0, 2000));
  return r;
}

// "timings: load X s, predict Y s" as `predict --timings` prints it.
void parse_timings(const std::string& log, WholeProcessRow& row) {
  const auto at = log.find("timings: load ");
  if (at == std::string::npos) return;
  double load = -1, predict = -1, write = -1, peak = -1;
  const int n = std::sscanf(log.c_str() + at, "timings: load %lf s, predict %lf s, write %lf s, peak RSS %lf MB", &load,
                            &predict, &write, &peak);
  if (n >= 2) {
    row.load_s = load;
    row.predict_s = predict;
  }
  if (n == 4) row.peak_rss_mb = peak;  // the child's own VmHWM: exactly its peak
}

std::string self_exe() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) throw Error("bench: cannot find this executable (/proc/self/exe)");
  return std::string(buf, static_cast<size_t>(n));
}

}  // namespace

RandomModelFiles save_random_model(const std::string& config, const std::string& dir, uint64_t seed, bool quiet) {
  RandomModelFiles f;
  f.config = config;
  f.label = label(config);
  const std::string stem = (fs::path(dir) / (f.label + "-seed" + std::to_string(seed))).string();
  f.stage1 = stem + "_stage1.pth.tar";
  f.stage2 = stem + "_stage2.pth.tar";
  f.tmpl = stem + "_template.npy";
  io::Config cfg = io::Config::load(config);
  const auto subjects = cfg.get_string_list("train_subjects");
  if (subjects.empty()) throw FormatError(config, "train_subjects is empty");
  f.condition = subjects.front();
  fs::create_directories(dir);
  if (!fs::exists(f.stage1) || !fs::exists(f.stage2) || !fs::exists(f.tmpl)) {
    if (!quiet) std::fprintf(stderr, "bench: saving random full-size %s checkpoints to %s_*\n", f.label.c_str(), stem.c_str());
    CodeTalker model = random_model(config, seed);
    write_state_dict_file(f.stage1, state_dict(*model->autoencoder));
    NamedArrays stage2;
    for (auto& kv : state_dict(*model))
      if (kv.first.rfind("autoencoder.", 0) != 0) stage2.push_back(std::move(kv));  // as the released save
    write_state_dict_file(f.stage2, stage2);
    const int64_t v3 = model->config().vertice_dim;
    std::mt19937 rng(static_cast<uint32_t>(seed));
    std::normal_distribution<float> n01(0.f, 0.1f);
    std::vector<float> face(static_cast<size_t>(v3));
    for (auto& x : face) x = n01(rng);
    io::write_npy(f.tmpl, io::Array::from_floats(face, {v3 / 3, 3}));
  }
  f.checkpoint_bytes = file_bytes(f.stage1) + file_bytes(f.stage2);
  return f;
}

std::vector<WholeProcessRow> run_whole_process_bench(const WholeProcessOptions& o, std::ostream& out) {
  if (o.configs.empty()) throw Error("bench: no config");
  if (o.dir.empty()) throw Error("bench --whole-process: no folder for the checkpoints");
  if (o.repeats < 1) throw Error("bench --whole-process: repeats must be at least 1");
  std::vector<std::string> binaries = {o.binary.empty() ? self_exe() : o.binary};
  for (const auto& b : o.compare) binaries.push_back(b);
  for (const auto& b : binaries)
    if (::access(b.c_str(), X_OK) != 0) throw Error("bench: " + b + " is not an executable");
  std::vector<WholeProcessRow> rows;
  out << "whole process: codetalker predict --mode " << o.mode << " as a child process, fastest of " << o.repeats
      << ", warm page cache\n";
  out << "config   audio  ckpt_MB    wall_s  load_s  predict_s  peakRSS_MB  RSS/ckpt  binary\n";
  for (const auto& config : o.configs) {
    const RandomModelFiles f = save_random_model(config, o.dir, o.seed, o.quiet);
    for (double secs : o.clips) {
      char name[64];
      std::snprintf(name, sizeof name, "clip-%gs.wav", secs);
      const std::string wav = (fs::path(o.dir) / name).string();
      if (!fs::exists(wav)) {
        // Speech-like noise: a gliding tone with noise (the content does not change the work).
        std::mt19937 rng(7);
        std::normal_distribution<float> n01(0.f, 1.f);
        std::vector<float> samples(static_cast<size_t>(secs * 16000));
        for (size_t i = 0; i < samples.size(); ++i) {
          const double t = static_cast<double>(i) / 16000.0;
          samples[i] = static_cast<float>(0.3 * std::sin(2 * M_PI * (150 + 50 * std::sin(t)) * t) + 0.05 * n01(rng));
        }
        io::write_wav(wav, samples, 16000);
      }
      for (const auto& p : {f.stage1, f.stage2, wav}) warm_page_cache(p);
      for (size_t bi = 0; bi < binaries.size(); ++bi) {
        const std::string& bin = binaries[bi];
        WholeProcessRow row;
        row.binary = bin;
        row.config = f.label;
        row.mode = o.mode;
        row.audio_s = secs;
        row.checkpoint_bytes = f.checkpoint_bytes;
        row.wall_s = 1e30;
        const std::string npy = (fs::path(o.dir) / ("out-" + std::to_string(bi) + ".npy")).string();
        std::vector<std::string> argv = {bin,          "-q",           "predict",     "--config", config,
                                         "--checkpoint", f.stage2,     "--vqvae",     f.stage1,   "--wav",
                                         wav,          "--template",   f.tmpl,        "--condition", f.condition,
                                         "--mode",     o.mode,         "--out",       npy};
        if (bi == 0) argv.push_back("--timings");
        for (int r = 0; r < o.repeats; ++r) {
          const ChildResult c = run_child(argv, (fs::path(o.dir) / "predict.log").string());
          if (c.wall_s < row.wall_s) {
            row.wall_s = c.wall_s;
            row.peak_rss_mb = c.peak_rss_mb;
            parse_timings(c.log, row);
          }
        }
        char buf[512];
        const double ckpt_mb = static_cast<double>(f.checkpoint_bytes) / 1048576.0;
        std::snprintf(buf, sizeof buf, "%-8s %5.0f %8.0f %9.2f %7s %10s %11.0f %9.2f  %s\n", f.label.c_str(), secs,
                      ckpt_mb, row.wall_s, row.load_s < 0 ? "-" : std::to_string(row.load_s).substr(0, 5).c_str(),
                      row.predict_s < 0 ? "-" : std::to_string(row.predict_s).substr(0, 5).c_str(), row.peak_rss_mb,
                      row.peak_rss_mb / ckpt_mb, bin.c_str());
        out << buf << std::flush;
        rows.push_back(row);
      }
    }
  }
  return rows;
}

std::string whole_process_json(const std::vector<WholeProcessRow>& rows) {
  nlohmann::json a = nlohmann::json::array();
  for (const auto& r : rows)
    a.push_back({{"binary", r.binary},
                 {"config", r.config},
                 {"mode", r.mode},
                 {"audio_s", r.audio_s},
                 {"wall_s", r.wall_s},
                 {"load_s", r.load_s},
                 {"predict_s", r.predict_s},
                 {"peak_rss_mb", r.peak_rss_mb},
                 {"checkpoint_bytes", r.checkpoint_bytes}});
  return nlohmann::json{{"whole_process", a}}.dump(1) + "\n";
}

LagSummary realtime_lag(const std::vector<double>& arrival_s, const std::vector<double>& compute_s,
                        const std::vector<int64_t>& frames, double fps) {
  if (arrival_s.size() != compute_s.size() || frames.size() != compute_s.size())
    throw Error("realtime_lag: one arrival, compute time and frame count per push");
  LagSummary s;
  double done = 0;  // when the previous push finished
  int64_t f = 0;
  for (size_t i = 0; i < arrival_s.size(); ++i) {
    done = std::max(done, arrival_s[i]) + compute_s[i];
    for (int64_t k = 0; k < frames[i]; ++k, ++f) {
      const double lag = done - static_cast<double>(f) / fps;
      if (f == 0) s.first = lag;
      s.last = lag;
      s.max = std::max(s.max, lag);
    }
  }
  return s;
}

std::vector<StreamBenchRow> run_stream_bench(const StreamBenchOptions& o, std::ostream& out) {
  if (o.configs.empty()) throw Error("bench --stream: no config");
  if (o.encoders.empty()) throw Error("bench --stream: no encoder");
  torch::NoGradGuard ng;
  std::vector<StreamBenchRow> rows;
  out << "config   mode   encoder      audio  frames  chunk  ahead  latency  ms/frame    RTF  lag first   last    max  "
         "growth  dev max   dev mean\n"
         "                                 s             s      s       ms                          s      s      s       "
         "s  (squared L2 vs offline cached)\n";
  for (const auto& path : o.configs) {
    CodeTalker model = random_model(path, o.seed);
    StreamOptions so = o.stream;
    EngineOptions cached_copies;
    cached_copies.bf16_products = so.bf16_products;
    cached_copies.int8_weights = so.int8_weights;
    so.weights = EngineWeights::prepare(model, true, cached_copies);  // once, as a loaded Animator holds them
    std::mt19937 rng(static_cast<uint32_t>(o.seed));
    std::normal_distribution<float> noise(0.f, 0.05f);
    std::vector<float> tmpl(static_cast<size_t>(model->config().vertice_dim));
    for (float& v : tmpl) v = noise(rng);
    const Style style{0, std::nullopt, 1.0};
    for (StreamEncoder enc : o.encoders) {  // warm-up (first-touch of the weights, allocator growth): 1 s, not timed
      std::vector<float> second(16000);
      for (float& v : second) v = noise(rng);
      so.encoder = enc;
      Streamer warm(model, tmpl, style, so);
      warm.push(second.data(), second.size());
    }
    for (double secs : o.clips) {
      std::vector<float> audio(static_cast<size_t>(secs * 16000));
      for (size_t i = 0; i < audio.size(); ++i)  // speech-like: a voiced tone with a syllable envelope, plus noise
        audio[i] = 0.3f * std::sin(0.06f * float(i)) * std::abs(std::sin(float(i) * 3.1416f * 4.f / 16000.f)) + noise(rng);
      torch::Tensor offline;  // the offline cached engine on the same clip, for the deviation
      if (o.deviation) {
        const auto norm = io::normalize_speech(audio);
        auto a = torch::from_blob(const_cast<float*>(norm.data()), {1, static_cast<int64_t>(norm.size())});
        EngineOptions eo{Mode::Cached, so.window, true, so.weights};
        eo.bf16_products = so.bf16_products;
        eo.int8_weights = so.int8_weights;
        offline = predict(model, a, torch::tensor(tmpl).unsqueeze(0), style, eo);
      }
      for (StreamEncoder enc : o.encoders) {
        so.encoder = enc;
        Streamer st(model, tmpl, style, so);
        const size_t chunk = std::max<size_t>(1, static_cast<size_t>(std::lround(st.chunk_s() * 16000)));
        std::vector<double> arrival, compute;
        std::vector<int64_t> frames;
        std::vector<float> all;
        Progress progress("stream " + label(path) + " " + stream_encoder_name(enc),
                          static_cast<int64_t>((audio.size() + chunk - 1) / chunk), "chunks", o.quiet);
        for (size_t at = 0; at < audio.size(); at += chunk) {
          const size_t n = std::min(chunk, audio.size() - at);
          const double t0 = now_s();
          const auto got = st.push(audio.data() + at, n);
          compute.push_back(now_s() - t0);
          arrival.push_back(static_cast<double>(at + n) / 16000.0);
          frames.push_back(static_cast<int64_t>(got.size()) / st.vertex_dim());
          all.insert(all.end(), got.begin(), got.end());
          progress.step();
        }
        progress.finish();
        const auto rest = st.finish();
        all.insert(all.end(), rest.begin(), rest.end());
        StreamBenchRow r;
        r.config = label(path);
        r.mode = mode_name(so.mode);
        r.encoder = stream_encoder_name(enc);
        r.audio_s = secs;
        for (int64_t k : frames) r.frames += k;
        r.latency_s = st.latency_s();
        r.chunk_s = st.chunk_s();
        r.lookahead_s = st.lookahead_s();
        r.context_s = st.context_s();
        double total = 0;
        for (double c : compute) total += c;
        r.compute_per_frame_ms = r.frames ? 1000.0 * total / static_cast<double>(r.frames) : 0;
        r.rtf = total / secs;
        r.lag = realtime_lag(arrival, compute, frames, st.fps());
        if (offline.defined()) {
          const int64_t V = st.vertex_dim(), T = static_cast<int64_t>(all.size()) / V;
          if (T != offline.size(0))
            throw Error("bench --stream: the stream gave " + std::to_string(T) + " frames, offline " +
                        std::to_string(offline.size(0)));
          r.deviation = lip_deviation(offline, torch::from_blob(all.data(), {T, V}), {});
          r.has_deviation = true;
        }
        char line[320];
        std::snprintf(line, sizeof line,
                      "%-8s %-6s %-11s %6.1f %7lld %6.2f %6.2f %8.0f %9.1f %6.2f %9.2f %6.2f %6.2f %7.2f",
                      r.config.c_str(), r.mode.c_str(), r.encoder.c_str(), r.audio_s, static_cast<long long>(r.frames),
                      r.chunk_s, r.lookahead_s, 1000 * r.latency_s, r.compute_per_frame_ms, r.rtf, r.lag.first,
                      r.lag.last, r.lag.max, r.lag.growth());
        out << line;
        if (r.has_deviation) {
          std::snprintf(line, sizeof line, "  %.3e  %.3e", r.deviation.max_sq, r.deviation.mean_sq);
          out << line;
        }
        out << "\n" << std::flush;
        rows.push_back(r);
      }
    }
  }
  return rows;
}

}  // namespace codetalker::infer
