// Data-parallel training (distributed.h, sampler.h) over loopback: the sampler's sharding
// and order, 2 ranks × accumulation K = 1 process × accumulation 2K (weights after a few
// optimizer steps), a killed worker making the survivor fail with a clear error within the
// timeout (started torchrun-style and by `train --nproc`), and resume with another world size.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include <nlohmann/json.hpp>

#include "codetalker/io/checkpoint.h"
#include "codetalker/io/file.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/models/wav2vec2.h"
#include "codetalker/train/sampler.h"
#include "test_support.h"
#include "tiny_dataset.h"

namespace fs = std::filesystem;
using namespace codetalker;

namespace {

// ---- the sampler ----

TEST(DistributedSampler, EverySampleOncePerEpochAcrossRanks) {
  for (int64_t n : {1, 5, 6, 7, 12, 13})
    for (int64_t world : {1, 2, 3, 4})
      for (int64_t accum : {1, 2, 3}) {
        std::multiset<int64_t> seen;
        int64_t steps = -1;
        for (int64_t r = 0; r < world; ++r) {
          EpochSampler s(n, 131, 2, world, r, accum);
          if (steps < 0) steps = s.steps();
          EXPECT_EQ(s.steps(), steps) << "ranks disagree on the number of steps";
          for (int64_t j = 0; j < s.steps(); ++j)
            for (const auto& mb : s.micro_batches(j)) seen.insert(mb.sample);
        }
        EXPECT_EQ(steps, (n + world * accum - 1) / (world * accum));
        ASSERT_EQ(static_cast<int64_t>(seen.size()), n) << "n " << n << " world " << world << " accum " << accum;
        for (int64_t i = 0; i < n; ++i) EXPECT_EQ(seen.count(i), 1u) << "sample " << i;
      }
}

TEST(DistributedSampler, RanksTimesAccumulationIsOneProcessWithTheProduct) {
  // Step j of one process with accumulation W·K visits, in its micro-batch k' = k·W + r,
  // the sample that rank r visits in its micro-batch k of step j.
  for (int64_t n : {6, 7, 13, 20})
    for (int64_t world : {2, 3})
      for (int64_t accum : {1, 2, 3}) {
        const EpochSampler one(n, 7, 5, 1, 0, world * accum);
        for (int64_t r = 0; r < world; ++r) {
          const EpochSampler s(n, 7, 5, world, r, accum);
          ASSERT_EQ(s.steps(), one.steps());
          for (int64_t j = 0; j < s.steps(); ++j) {
            EXPECT_EQ(s.step_samples(j), one.step_samples(j));
            const auto mine = s.micro_batches(j), ref = one.micro_batches(j);
            for (size_t k = 0; k < mine.size(); ++k) {
              const size_t kk = k * static_cast<size_t>(world) + static_cast<size_t>(r);
              ASSERT_LT(kk, ref.size());
              EXPECT_EQ(mine[k].sample, ref[kk].sample) << "n " << n << " W " << world << " K " << accum;
              EXPECT_EQ(mine[k].position, ref[kk].position);
            }
          }
        }
      }
  // The shuffled order is the seeded one, different per epoch, the same for any world size.
  EXPECT_NE(epoch_order(20, 7, 0), epoch_order(20, 7, 1));
  EXPECT_EQ(EpochSampler(20, 7, 3, 2, 0, 1).micro_batches(0)[0].sample, epoch_order(20, 7, 3)[0]);
  EXPECT_NE(sample_seed(7, 0, 1), sample_seed(7, 0, 2));
  EXPECT_NE(sample_seed(7, 0, 1), sample_seed(7, 1, 1));
  EXPECT_THROW(EpochSampler(5, 1, 0, 2, 2, 1), std::exception);
  EXPECT_THROW(EpochSampler(5, 1, 0, 1, 0, 0), std::exception);
}

// ---- processes ----

struct Proc {
  pid_t pid = -1;
  std::string log;  // its stdout + stderr
};

Proc spawn(const std::vector<std::string>& args, const std::vector<std::string>& env, const std::string& log) {
  std::vector<std::string> e;
  for (char** p = environ; *p; ++p) {
    const std::string s = *p;
    bool ours = false;
    for (const char* k : {"RANK=", "WORLD_SIZE=", "MASTER_ADDR=", "MASTER_PORT=", "LOCAL_RANK="}) ours |= s.rfind(k, 0) == 0;
    if (!ours) e.push_back(s);
  }
  e.insert(e.end(), env.begin(), env.end());
  std::vector<char*> argv, envp;
  for (const auto& s : args) argv.push_back(const_cast<char*>(s.c_str()));
  argv.push_back(nullptr);
  for (const auto& s : e) envp.push_back(const_cast<char*>(s.c_str()));
  envp.push_back(nullptr);
  Proc p;
  p.log = log;
  p.pid = fork();
  if (p.pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    execve(argv[0], argv.data(), envp.data());
    _exit(127);
  }
  return p;
}

// Exit status (negative: the signal), or 1000 when it did not end within `seconds` (then killed).
int wait_for(const Proc& p, double seconds) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  int status = 0;
  while (waitpid(p.pid, &status, WNOHANG) == 0) {
    if (std::chrono::steady_clock::now() > until) {
      ::kill(p.pid, SIGKILL);
      waitpid(p.pid, &status, 0);
      return 1000;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

int free_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t n = sizeof a;
  ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n);
  ::close(s);
  return ntohs(a.sin_port);
}

// `codetalker --threads 1 -q train` of stage I on the tiny dataset (dropout left on: the
// per-sample seeds make its masks independent of the rank a sample runs on).
std::vector<std::string> train_args(const std::string& root, const std::string& out, std::vector<std::string> extra,
                                    std::vector<std::string> flags = {}, const std::string& timeout = "20") {
  std::vector<std::string> a = {test::cli_path(), "--threads", "1", "-q", "train", "--config",
                                test::source_dir() + "/config/vocaset/stage1.yaml", "--dist-timeout", timeout};
  a.insert(a.end(), flags.begin(), flags.end());
  auto o = test::tiny_overrides(root, out);
  o.insert(o.end(), {"in_dim", std::to_string(test::kTinyVerts * 3), "base_lr", "0.001", "print_freq", "1",
                     "eval_freq", "1", "save_freq", "1"});
  o.insert(o.end(), extra.begin(), extra.end());
  a.insert(a.end(), o.begin(), o.end());
  return a;
}

int run_train(const std::vector<std::string>& args, const std::string& log, double seconds = 120) {
  Proc p = spawn(args, {}, log);
  const int rc = wait_for(p, seconds);
  if (rc != 0) ADD_FAILURE() << "exit " << rc << ":\n" << slurp(log);
  return rc;
}

std::map<std::string, torch::Tensor> weights(const std::string& out) {
  std::map<std::string, torch::Tensor> w;
  for (auto& kv : read_state_dict_file(out + "/model/model.pth.tar")) w[kv.first] = to_tensor(kv.second);
  return w;
}

// max |a − b| / max |a| over all tensors.
double relative_diff(const std::map<std::string, torch::Tensor>& a, const std::map<std::string, torch::Tensor>& b) {
  double diff = 0, scale = 0;
  EXPECT_EQ(a.size(), b.size());
  for (const auto& kv : a) {
    auto it = b.find(kv.first);
    if (it == b.end()) {
      ADD_FAILURE() << "missing " << kv.first;
      continue;
    }
    diff = std::max(diff, (kv.second - it->second).abs().max().item<double>());
    scale = std::max(scale, kv.second.abs().max().item<double>());
  }
  return diff / std::max(scale, 1e-30);
}

std::vector<nlohmann::json> read_log(const std::string& dir, const char* kind) {
  std::vector<nlohmann::json> out;
  std::ifstream f(dir + "/train_log.jsonl");
  std::string line;
  while (std::getline(f, line)) {
    auto j = nlohmann::json::parse(line);
    if (j["kind"] == kind) out.push_back(j);
  }
  return out;
}

constexpr double kTolerance = 1e-6;  // max abs difference relative to the largest weight

TEST(DistributedTraining, TwoRanksEqualOneProcessWithTwiceTheAccumulation) {
  const std::string root = test::make_tiny_dataset("ddp-data-1");
  const std::string base = test::temp_dir("ddp-equal");
  // 6 training sequences: W·K = 2 gives 3 steps per epoch, W·K = 4 gives 2 (the last one
  // of 2 samples: rank 1 has a single micro-batch in it). Two epochs: 6 and 4 steps.
  // 2 ranks sum 2 gradients in the same order as one process accumulating 2: bit-identical
  // with the released AdamW. With 4 the summation order differs ((a+c)+(b+d) against
  // ((a+b)+c)+d): float rounding, which Adam turns into ±lr steps where a gradient is
  // mathematically zero and numerically noise (biases ahead of an instance norm); SGD keeps
  // rounding at rounding size, so that case runs with SGD.
  struct Case {
    std::string name;
    int nproc, accum;
    bool sgd;
  };
  for (const Case& c : {Case{"2x1", 2, 1, false}, Case{"1x2", 1, 2, false}, Case{"2x2", 2, 2, true},
                        Case{"1x4", 1, 4, true}, Case{"1x1", 1, 1, false}}) {
    std::vector<std::string> flags, extra = {"epochs", "2", "grad_accum", std::to_string(c.accum)};
    if (c.nproc > 1) flags = {"--nproc", std::to_string(c.nproc)};
    if (c.sgd) extra.insert(extra.end(), {"use_sgd", "True", "momentum", "0.9", "weight_decay", "0.0"});
    ASSERT_EQ(run_train(train_args(root, base + "/" + c.name, extra, flags), base + "/" + c.name + ".log"), 0)
        << c.name;
  }
  const double d21 = relative_diff(weights(base + "/1x2"), weights(base + "/2x1"));
  const double d22 = relative_diff(weights(base + "/1x4"), weights(base + "/2x2"));
  const double d11 = relative_diff(weights(base + "/1x2"), weights(base + "/1x1"));
  std::printf("max |w(1 process) - w(2 ranks)| / max |w|: 2x1 vs 1x2 %.3g, 2x2 vs 1x4 %.3g; 1x1 vs 1x2 %.3g\n", d21,
              d22, d11);
  EXPECT_LE(d21, kTolerance);
  EXPECT_LE(d22, kTolerance);
  EXPECT_GT(d11, 1e-3) << "accumulation changed nothing: the comparison above would prove nothing";
  // max_steps-style counters: optimizer steps; the logs of rank 0 hold the means over all ranks.
  EXPECT_EQ(read_log(base + "/2x1", "epoch").back()["step"].get<int>(), 6);
  EXPECT_EQ(read_log(base + "/2x2", "epoch").back()["step"].get<int>(), 4);
  auto e1 = read_log(base + "/1x2", "epoch"), e2 = read_log(base + "/2x1", "epoch");
  ASSERT_EQ(e1.size(), 2u);
  ASSERT_EQ(e2.size(), 2u);
  EXPECT_NEAR(e1[0]["loss"].get<double>(), e2[0]["loss"].get<double>(), 1e-6);
  auto v1 = read_log(base + "/1x2", "val"), v2 = read_log(base + "/2x1", "val");
  ASSERT_EQ(v2.size(), 2u);
  EXPECT_EQ(v2.back()["sequences"].get<int>(), 2);  // the two validation sequences, one per rank
  EXPECT_NEAR(v1.back()["loss"].get<double>(), v2.back()["loss"].get<double>(), 1e-6);
  // Only rank 0 writes: one log line per step.
  EXPECT_EQ(read_log(base + "/2x1", "step").size(), 6u);
}

TEST(DistributedTraining, ResumesWithAnotherWorldSize) {
  const std::string root = test::make_tiny_dataset("ddp-data-2");
  const std::string base = test::temp_dir("ddp-resume");
  // Reference: one process, accumulation 2, 4 epochs. Then 2 ranks for 2 epochs resumed by
  // one process (accumulation 2) for 2 more, and the other way round.
  ASSERT_EQ(run_train(train_args(root, base + "/ref", {"epochs", "4", "grad_accum", "2"}), base + "/ref.log"), 0);
  const std::string a = base + "/a", b = base + "/b";
  ASSERT_EQ(run_train(train_args(root, a, {"epochs", "2"}, {"--nproc", "2"}), a + ".log"), 0);
  ASSERT_EQ(run_train(train_args(root, a, {"epochs", "4", "grad_accum", "2", "resume", a + "/model/model.pth.tar"}),
                      a + "2.log"),
            0);
  // `resume auto`: a fresh start where there is no state yet, then the state of save_path.
  ASSERT_EQ(run_train(train_args(root, b, {"epochs", "2", "grad_accum", "2", "resume", "auto"}), b + ".log"), 0);
  ASSERT_EQ(run_train(train_args(root, b, {"epochs", "4", "resume", "auto"}, {"--nproc", "2"}), b + "2.log"), 0);
  const auto ref = weights(base + "/ref");
  const double da = relative_diff(ref, weights(a)), db = relative_diff(ref, weights(b));
  std::printf("resumed with another world size vs uninterrupted: 2->1 ranks %.3g, 1->2 ranks %.3g\n", da, db);
  EXPECT_LE(da, kTolerance);
  EXPECT_LE(db, kTolerance);
  EXPECT_EQ(read_log(a, "epoch").back()["step"].get<int>(), 12);
  EXPECT_EQ(read_log(b, "epoch").back()["epoch"].get<int>(), 4);
}

TEST(DistributedTraining, AKilledWorkerMakesTheOtherFailWithinTheTimeout) {
  const std::string root = test::make_tiny_dataset("ddp-data-3");
  const std::string out = test::temp_dir("ddp-kill");
  const auto args = train_args(root, out, {"epochs", "100000"});
  const std::string port = std::to_string(free_port());
  // Started as torchrun starts workers: the environment only.
  std::vector<Proc> ranks;
  for (int r = 0; r < 2; ++r)
    ranks.push_back(spawn(args, {"MASTER_ADDR=127.0.0.1", "MASTER_PORT=" + port, "RANK=" + std::to_string(r),
                                 "LOCAL_RANK=" + std::to_string(r), "WORLD_SIZE=2"},
                          out + "/rank" + std::to_string(r) + ".log"));
  // Training runs (rank 0 has logged steps), then rank 1 dies.
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (read_log(out, "step").size() < 5 && std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_GE(read_log(out, "step").size(), 5u) << slurp(ranks[0].log);
  ::kill(ranks[1].pid, SIGKILL);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(wait_for(ranks[1], 10), -SIGKILL);
  const int rc = wait_for(ranks[0], 30);  // --dist-timeout 20, plus start-up slack
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::string msg = slurp(ranks[0].log);
  EXPECT_NE(rc, 0) << msg;
  EXPECT_NE(rc, 1000) << "rank 0 hung after rank 1 was killed";
  EXPECT_NE(msg.find("rank 0 of 2"), std::string::npos) << msg;
  EXPECT_NE(msg.find("failed"), std::string::npos) << msg;
  std::printf("rank 0 exited %.2f s after rank 1 was killed: %s", took, msg.c_str());

  // The same through the launcher: it names the killed rank and stops the other.
  const std::string out2 = test::temp_dir("ddp-kill-launcher");
  auto args2 = train_args(root, out2, {"epochs", "100000"}, {"--nproc", "2"});
  Proc launcher = spawn(args2, {}, out2 + ".log");
  const auto until2 = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (read_log(out2, "step").size() < 5 && std::chrono::steady_clock::now() < until2)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_GE(read_log(out2, "step").size(), 5u) << slurp(launcher.log);
  // The launcher's child with RANK=1.
  pid_t victim = -1;
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream st(e.path() / "stat");
    std::string statline((std::istreambuf_iterator<char>(st)), {});
    const auto close = statline.rfind(')');
    if (close == std::string::npos) continue;
    int ppid = 0;
    char state = 0;
    if (std::sscanf(statline.c_str() + close + 1, " %c %d", &state, &ppid) != 2 || ppid != launcher.pid) continue;
    const std::string env = slurp((e.path() / "environ").string());
    if (env.find(std::string("RANK=1\0", 7)) != std::string::npos && env.find("LOCAL_RANK=1") != std::string::npos)
      victim = std::stoi(name);
  }
  ASSERT_GT(victim, 0) << "no worker with RANK=1 under the launcher";
  ::kill(victim, SIGKILL);
  const int rc2 = wait_for(launcher, 40);
  const std::string msg2 = slurp(launcher.log);
  EXPECT_NE(rc2, 0) << msg2;
  EXPECT_NE(rc2, 1000) << "the launcher hung after a worker was killed";
  EXPECT_NE(msg2.find("worker rank 1 of 2 failed (killed by signal 9"), std::string::npos) << msg2;
}

TEST(DistributedTraining, AStoppedWorkerMakesTheOtherFailAfterTheTimeout) {
  const std::string root = test::make_tiny_dataset("ddp-data-4");
  const std::string out = test::temp_dir("ddp-stop");
  const auto args = train_args(root, out, {"epochs", "100000"}, {}, "5");
  const std::string port = std::to_string(free_port());
  std::vector<Proc> ranks;
  for (int r = 0; r < 2; ++r)
    ranks.push_back(spawn(args, {"MASTER_ADDR=127.0.0.1", "MASTER_PORT=" + port, "RANK=" + std::to_string(r),
                                 "WORLD_SIZE=2"},
                          out + "/rank" + std::to_string(r) + ".log"));
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (read_log(out, "step").size() < 5 && std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_GE(read_log(out, "step").size(), 5u) << slurp(ranks[0].log);
  ::kill(ranks[1].pid, SIGSTOP);  // alive, connected, silent: only the timeout can tell
  const int rc = wait_for(ranks[0], 30);
  ::kill(ranks[1].pid, SIGKILL);
  wait_for(ranks[1], 10);
  const std::string msg = slurp(ranks[0].log);
  EXPECT_NE(rc, 1000) << "rank 0 hung behind a stopped rank 1";
  EXPECT_NE(rc, 0) << msg;
  EXPECT_NE(msg.find("rank 0 of 2"), std::string::npos) << msg;
  EXPECT_NE(msg.find("--dist-timeout 5 s"), std::string::npos) << msg;
  EXPECT_NE(msg.find("Timed out"), std::string::npos) << msg;
}

TEST(DistributedTraining, StageTwoTwoRanksEqualOneProcessWithTwiceTheAccumulation) {
  const std::string root = test::make_tiny_dataset("ddp-data-5");
  const std::string base = test::temp_dir("ddp-stage2");
  ASSERT_EQ(run_train(train_args(root, base + "/s1", {"epochs", "1"}), base + "/s1.log"), 0);
  // A tiny wav2vec2 (its feature masking is random in training: the per-sample seeds cover it).
  const std::string w2v = test::write_tiny_wav2vec2_config(base + "/wav2vec2");
  Wav2Vec2Model w(Wav2Vec2Config::from_json_file(w2v + "/config.json"));
  io::write_checkpoint(w2v + "/pytorch_model.bin", state_dict(*w), "");
  auto stage2 = [&](const std::string& name, const std::string& accum, std::vector<std::string> flags) {
    std::vector<std::string> a = {test::cli_path(), "--threads", "1", "-q", "train", "--config",
                                  test::source_dir() + "/config/vocaset/stage2.yaml", "--dist-timeout", "20"};
    a.insert(a.end(), flags.begin(), flags.end());
    auto o = test::tiny_overrides(root, base + "/" + name);
    o.insert(o.end(), {"in_dim", std::to_string(test::kTinyVerts * 3), "vertice_dim", std::to_string(test::kTinyVerts * 3),
                       "feature_dim", "32", "num_layers", "1", "epochs", "2", "grad_accum", accum,
                       "vqvae_pretrained_path", base + "/s1/model/model.pth.tar", "wav2vec2model_path", w2v});
    a.insert(a.end(), o.begin(), o.end());
    return run_train(a, base + "/" + name + ".log");
  };
  ASSERT_EQ(stage2("2x1", "1", {"--nproc", "2"}), 0);
  ASSERT_EQ(stage2("1x2", "2", {}), 0);
  const double d = relative_diff(weights(base + "/1x2"), weights(base + "/2x1"));
  std::printf("stage II: max |w(1 process x 2) - w(2 ranks x 1)| / max |w|: %.3g\n", d);
  EXPECT_LE(d, kTolerance);
  auto v1 = read_log(base + "/1x2", "val"), v2 = read_log(base + "/2x1", "val");
  ASSERT_FALSE(v2.empty());
  EXPECT_EQ(v2.back()["evaluations"].get<int>(), 2 * 3);  // unseen subject: every condition, over both ranks
  EXPECT_NEAR(v1.back()["loss"].get<double>(), v2.back()["loss"].get<double>(), 1e-6);
}

}  // namespace
