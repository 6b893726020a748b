#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <thread>

#include <poll.h>

#include "codetalker/codetalker.h"
#include "codetalker/models/load.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/error.h"
#include "codetalker/runtime.h"
#include "command.h"
#include "config_args.h"
#include "precision_args.h"
#include "template_args.h"

namespace codetalker::cli {

namespace {

struct StreamArgs {
  ConfigArgs cfg;
  std::string checkpoint, vqvae, wav2vec2, condition, input = "-", wav, out = "-", format = "jsonl", mode = "cached",
              encoder = "incremental";
  bool realtime = false;
  TemplateArgs face;
  PrecisionArgs precision;
  StreamSettings opts;
};

// One self-contained .npy record (k, dim) float32: np.load() reads them one after another.
void write_npy_record(std::FILE* f, const float* data, int64_t rows, int64_t dim) {
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + std::to_string(rows) + ", " +
                       std::to_string(dim) + "), }";
  const size_t total = 10 + header.size() + 1;
  header.append((64 - total % 64) % 64, ' ');
  header += '\n';
  const unsigned char magic[8] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
  const uint16_t len = static_cast<uint16_t>(header.size());
  std::fwrite(magic, 1, 8, f);
  const unsigned char l[2] = {static_cast<unsigned char>(len & 0xff), static_cast<unsigned char>(len >> 8)};
  std::fwrite(l, 1, 2, f);
  std::fwrite(header.data(), 1, header.size(), f);
  std::fwrite(data, sizeof(float), static_cast<size_t>(rows * dim), f);
}

}  // namespace

Command stream_command() {
  return {"stream", "Animate live speech: raw 16 kHz PCM in, frames out as soon as they are determined",
          [](CLI::App& sub, const GlobalOptions& g) {
            auto a = std::make_shared<StreamArgs>();
            a->cfg.add_to(sub);
            sub.add_option("--checkpoint", a->checkpoint, "Stage-II checkpoint (default: the config's model_path)");
            sub.add_option("--vqvae", a->vqvae, "Stage-I checkpoint (default: vqvae_pretrained_path)");
            sub.add_option("--wav2vec2", a->wav2vec2, "Hugging Face wav2vec2 folder (architecture only)");
            a->face.add_to(sub);
            sub.add_option("--condition", a->condition, "Speaking style: a training subject")->required();
            sub.add_option("--input", a->input, "Raw signed 16-bit little-endian mono 16 kHz PCM ('-' = stdin)")
                ->capture_default_str();
            sub.add_option("--wav", a->wav, "Read a clip instead of raw PCM (WAV, FLAC, MP3, OGG, M4A, Opus, or a video's audio track)");
            a->precision.add_to(sub);
            sub.add_flag("--realtime", a->realtime, "Feed --input/--wav at the speed of speech (for latency tests)");
            sub.add_option("--out", a->out, "Output ('-' = stdout; a file is written to a temporary and renamed)")
                ->capture_default_str();
            sub.add_option("--format", a->format,
                           "jsonl: one {\"frame\",\"time\",\"vertices\"} object per line; npy: consecutive .npy "
                           "records (k, V*3) float32, one per emitted batch")
                ->check(CLI::IsMember({"jsonl", "npy"}))
                ->capture_default_str();
            sub.add_option("--mode", a->mode, "Engine inside the loop: cached (constant work per frame: real time on 2 cores) or window")
                ->check(CLI::IsMember({"window", "cached"}))
                ->capture_default_str();
            sub.add_option("--window", a->opts.window, "Stage-I frames seen inside the loop")
                ->check(CLI::PositiveNumber)
                ->capture_default_str();
            sub.add_option("--chunk", a->opts.chunk_s, "Audio per encoder call (s; default 0.1 VOCASET, 0.2 BIWI)");
            sub.add_option("--lookahead", a->opts.lookahead_s, "Future audio the encoder sees (s; default 0.1 VOCASET, 0.08 BIWI)");
            sub.add_option("--context", a->opts.context_s, "Past audio the encoder sees (s)")->capture_default_str();
            sub.add_option("--encoder", a->encoder,
                           "Speech encoder: incremental (each sample encoded once) or window (re-encodes context + chunk "
                           "+ look-ahead every chunk)")
                ->check(CLI::IsMember({"incremental", "window"}))
                ->capture_default_str();
            return [a, &g]() {
              io::Config cfg = a->cfg.load();
              if (a->checkpoint.empty() && cfg.has("model_path") && !cfg.is_null("model_path"))
                a->checkpoint = cfg.get_string("model_path");
              if (a->checkpoint.empty()) throw Error("no stage-II checkpoint: --checkpoint or model_path in the config");
              if (stage2_decoder(cfg) != StageIIDecoder::Regression)
                throw Error("stream does not support decoder ce (" + a->cfg.path +
                            "): its frames come from the non-causal stage-I decode of all codes; use predict");
              AnimatorOptions ao{a->cfg.path, a->checkpoint, a->vqvae, a->wav2vec2, a->cfg.overrides};
              ao.mode = EngineMode::Cached;  // prepares the reduced-precision copies the stream reads
              a->precision.apply(ao);
              const Animator model(ao);
              a->opts.mode = parse_engine_mode(a->mode);
              a->opts.window_encoder = a->encoder == "window";
              const auto tmpl = a->face.load(model.vertex_dim() / 3);
              Stream st = model.stream(tmpl.data(), tmpl.size(), {a->condition}, a->opts);
              if (!g.quiet)
                std::fprintf(stderr, "stream: %.0f fps, algorithmic latency %.0f ms (chunk %.2f s, look-ahead %.2f s)\n",
                             st.fps(), st.latency_s() * 1000, st.chunk_s(), st.lookahead_s());
              namespace fs = std::filesystem;
              std::FILE* out = stdout;
              std::string tmp;
              if (a->out != "-") {
                tmp = a->out + ".partial";
                out = std::fopen(tmp.c_str(), "wb");
                if (!out) throw Error("cannot write " + tmp + ": " + std::strerror(errno));
              }
              const int64_t V = st.vertex_dim();
              auto emit = [&](const std::vector<float>& frames) {
                const int64_t k = static_cast<int64_t>(frames.size()) / V;
                if (k == 0) return;
                if (a->format == "npy") {
                  write_npy_record(out, frames.data(), k, V);
                } else {
                  const int64_t first = st.frames_emitted() - k;
                  for (int64_t r = 0; r < k; ++r) {
                    std::fprintf(out, "{\"frame\":%lld,\"time\":%.4f,\"vertices\":[", static_cast<long long>(first + r),
                                 static_cast<double>(first + r) / st.fps());
                    for (int64_t j = 0; j < V; ++j) std::fprintf(out, j ? ",%.6g" : "%.6g", frames[r * V + j]);
                    std::fputs("]}\n", out);
                  }
                }
                std::fflush(out);
              };
              const size_t block = 320;  // 20 ms pieces
              const auto start = std::chrono::steady_clock::now();
              int64_t fed = 0;
              auto pace = [&](size_t n) {
                fed += static_cast<int64_t>(n);
                if (a->realtime) {
                  park_blas_threads();  // asleep while the speech is "spoken", not spinning
                  std::this_thread::sleep_until(start + std::chrono::microseconds(fed * 1000000 / 16000));
                }
              };
              try {
                if (!a->wav.empty()) {
                  auto speech = io::load_speech_16k(a->wav).samples;
                  for (size_t i = 0; i < speech.size(); i += block) {
                    const size_t n = std::min(block, speech.size() - i);
                    pace(n);
                    emit(st.push(speech.data() + i, n));
                  }
                } else {
                  std::FILE* in = a->input == "-" ? stdin : std::fopen(a->input.c_str(), "rb");
                  if (!in) throw Error("cannot read " + a->input + ": " + std::strerror(errno));
                  std::vector<int16_t> pcm(block);
                  std::vector<float> x(block);
                  unsigned char odd = 0;
                  bool have_odd = false;
                  size_t n;
                  auto wait_for_input = [&] {
                    pollfd p{fileno(in), POLLIN, 0};
                    if (poll(&p, 1, 0) == 0) park_blas_threads();  // no audio yet: a live source
                  };
                  for (;;) {
                    wait_for_input();
                    if ((n = std::fread(pcm.data(), 2, block, in)) == 0) break;
                    for (size_t i = 0; i < n; ++i) x[i] = static_cast<float>(pcm[i]) / 32768.0f;
                    pace(n);
                    emit(st.push(x.data(), n));
                  }
                  have_odd = std::fread(&odd, 1, 1, in) == 1;
                  if (in != stdin) std::fclose(in);
                  if (have_odd) throw FormatError(a->input, "odd byte count: not 16-bit PCM");
                }
                emit(st.finish());
              } catch (...) {
                if (out != stdout) {
                  std::fclose(out);
                  std::remove(tmp.c_str());
                }
                throw;
              }
              if (out != stdout) {
                if (std::fclose(out) != 0) throw Error("cannot write " + tmp);
                fs::rename(tmp, a->out);
              }
              if (!g.quiet)
                std::fprintf(stderr, "stream: %lld frames from %.2f s of audio\n",
                             static_cast<long long>(st.frames_emitted()), static_cast<double>(st.samples_received()) / 16000);
              return 0;
            };
          }};
}

}  // namespace codetalker::cli
