// The training state as one consistent unit (train_state.h): a run SIGKILLed at random
// moments (every third one inside a save, held open by a fault-injection delay) and
// resumed each time ends with the weights of an uninterrupted run, and no file under a
// final name is ever incomplete; the resume reader refuses mismatched or foreign state
// with an error naming the file.
//
// No kill depends on timing luck: a kill aimed at a save waits until the process sits in a
// save's commit, held there for the longest delay the fault injection allows (10 s), and a
// random kill waits for a random number of new lines in the run's log (a step each), so a
// run never finishes before its kill however loaded the machine is.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <thread>

#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/train/stage1.h"
#include "codetalker/train/train_state.h"
#include "test_support.h"
#include "tiny_dataset.h"

namespace fs = std::filesystem;
using namespace codetalker;

namespace {

std::vector<std::string> train_args(const std::string& root, const std::string& out, const std::string& resume) {
  std::vector<std::string> a = {test::cli_path(), "-q", "train", "--config", test::source_dir() + "/config/vocaset/stage1.yaml"};
  auto o = test::tiny_overrides(root, out);
  o.insert(o.end(), {"in_dim", std::to_string(test::kTinyVerts * 3), "base_lr", "0.001", "epochs", "40", "dropout",
                     "0", "save_freq", "1", "eval_freq", "5", "print_freq", "1"});
  if (!resume.empty()) o.insert(o.end(), {"resume", resume});
  a.insert(a.end(), o.begin(), o.end());
  return a;
}

// Runs the CLI with `args`; `commit_delay_ms` > 0 holds each of its saves open that long
// before the rename (CODETALKER_FAULT_COMMIT_DELAY_MS, io/file.cpp).
pid_t spawn(const std::vector<std::string>& args, int commit_delay_ms = 0) {
  std::vector<std::string> env;
  for (char** e = environ; *e; ++e)
    if (std::strncmp(*e, "CODETALKER_FAULT_", 17) != 0) env.emplace_back(*e);
  if (commit_delay_ms > 0) env.push_back("CODETALKER_FAULT_COMMIT_DELAY_MS=" + std::to_string(commit_delay_ms));
  std::vector<char*> argv, envp;
  for (const auto& s : args) argv.push_back(const_cast<char*>(s.c_str()));
  for (const auto& s : env) envp.push_back(const_cast<char*>(s.c_str()));
  argv.push_back(nullptr);
  envp.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    // Below the test's own priority: on a loaded machine the trainer waits, not the killer.
    if (nice(5) == -1) _exit(126);
    execve(argv[0], argv.data(), envp.data());
    _exit(127);
  }
  return pid;
}

int wait_exit(pid_t pid) {
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
}

bool is_temporary(const std::string& name) { return name.find(".tmp.") != std::string::npos; }

// Every file under a final name in model/ is complete: checkpoints and states load, the
// record parses and names files that exist.
void expect_complete(const std::string& model, int kill) {
  if (!fs::exists(model)) return;
  for (const auto& e : fs::recursive_directory_iterator(model)) {
    if (!e.is_regular_file()) continue;
    const std::string p = e.path().string(), name = e.path().filename().string();
    if (is_temporary(name)) continue;
    if (name.size() > 4 && (name.substr(name.size() - 4) == ".pth" || name.substr(name.size() - 4) == ".tar")) {
      EXPECT_NO_THROW(read_state_dict_file(p)) << "kill " << kill << ": incomplete " << p;
    } else if (name == "train_state.json") {
      auto bytes = io::read_file(p);
      nlohmann::json j;
      EXPECT_NO_THROW(j = nlohmann::json::parse(bytes.begin(), bytes.end())) << "kill " << kill << ": " << p;
      if (!j.is_object()) continue;
      EXPECT_TRUE(fs::exists(model + "/" + j["checkpoint"]["file"].get<std::string>())) << "kill " << kill;
      EXPECT_TRUE(fs::exists(model + "/" + j["state"]["file"].get<std::string>())) << "kill " << kill;
    }
  }
}

// The temporaries in `dirs`, by path.
std::set<std::string> temporaries(const std::vector<std::string>& dirs) {
  std::set<std::string> out;
  for (const auto& d : dirs) {
    std::error_code ec;
    for (fs::directory_iterator it(d, ec), e; !ec && it != e; it.increment(ec))
      if (is_temporary(it->path().filename().string())) out.insert(it->path().string());
  }
  return out;
}

// Whether `dirs` hold a temporary that is not in `old` (a save begun since).
bool new_temporary(const std::vector<std::string>& dirs, const std::set<std::string>& old) {
  for (const auto& t : temporaries(dirs))
    if (!old.count(t)) return true;
  return false;
}

// SIGKILLs `pid` the moment a new temporary file appears in one of `dirs` (a save has begun;
// the process was started with a commit delay, so the kill lands before the rename), or
// after `timeout_s`. Returns whether a save start triggered it. Polls the folders rather
// than relying on inotify, which a sandbox may not offer.
bool kill_when_a_save_starts(pid_t pid, const std::vector<std::string>& dirs, const std::set<std::string>& old,
                             double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  bool started = false;
  while (!started && std::chrono::steady_clock::now() < end) {
    started = new_temporary(dirs, old);
    if (!started) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  ::kill(pid, SIGKILL);
  return started;
}

// Lines in the run's log (print_freq 1: one per optimizer step, plus epoch/val lines).
int64_t log_lines(const std::string& run) {
  std::ifstream f(run + "/train_log.jsonl");
  int64_t n = 0;
  for (std::string line; std::getline(f, line);) ++n;
  return n;
}

// SIGKILLs `pid` once the run's log has `lines` lines (after a further `extra_ms`, so the kill
// lands anywhere inside a step), or after `timeout_s` (a run that failed or finished).
void kill_at_log_lines(pid_t pid, const std::string& run, int64_t lines, int extra_ms, double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (log_lines(run) < lines && std::chrono::steady_clock::now() < end)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  std::this_thread::sleep_for(std::chrono::milliseconds(extra_ms));
  ::kill(pid, SIGKILL);
}

std::map<std::string, torch::Tensor> weights(const std::string& ckpt) {
  std::map<std::string, torch::Tensor> w;
  for (auto& kv : read_state_dict_file(ckpt)) w[kv.first] = to_tensor(kv.second);
  return w;
}

}  // namespace

TEST(TrainState, SigkilledTenTimesAndResumedEndsWithTheUninterruptedWeights) {
  const std::string root = test::make_tiny_dataset("trainstate-data");
  const std::string base = test::temp_dir("trainstate");
  const std::string ref = base + "/ref", run = base + "/run";
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(wait_exit(spawn(train_args(root, ref, ""))), 0);
  const double full_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  std::mt19937 rng(7);
  // A random kill lands after 0..8 new log lines (0: during the process start), so ten of them
  // take at most ~90 of the run's 240 steps: the run cannot end before the tenth.
  std::uniform_int_distribution<int> lines_ahead(0, 8), extra_ms(0, 4);
  int kills = 0, launches = 0, in_save = 0, aimed = 0, aimed_inside = 0;
  for (; launches < 40; ++launches) {
    const bool resumable = fs::exists(run + "/model/train_state.json");
    // Every third kill is aimed at a save (and the last one too if none was yet): the
    // process holds each save's temporary (up to 10 s) before committing it, and is killed then.
    const bool aim = kills < 10 && resumable && (kills % 3 == 2 || (kills == 9 && aimed == 0));
    const std::vector<std::string> dirs = {run + "/model", run + "/model/state"};
    const auto leftovers = temporaries(dirs);
    const int64_t lines_before = log_lines(run);
    const pid_t pid = spawn(train_args(root, run, resumable ? run + "/model/model.pth.tar" : ""), aim ? 10000 : 0);
    if (kills < 10) {
      if (aim) {
        aimed += kill_when_a_save_starts(pid, dirs, leftovers, 3 * full_s + 5) ? 1 : 0;
      } else {
        kill_at_log_lines(pid, run, lines_before + lines_ahead(rng), extra_ms(rng), 3 * full_s + 5);
      }
      const int rc = wait_exit(pid);
      if (rc == -SIGKILL) {
        ++kills;
        expect_complete(run + "/model", kills);
        // A temporary this launch made and left: the kill landed inside one of its saves.
        const bool inside = new_temporary(dirs, leftovers);
        in_save += inside ? 1 : 0;
        aimed_inside += aim && inside ? 1 : 0;
        continue;
      }
      ASSERT_EQ(rc, 0) << "launch " << launches;
      break;  // it finished before the kill
    }
    ASSERT_EQ(wait_exit(pid), 0) << "launch " << launches;
    break;
  }
  EXPECT_GE(kills, 8) << "too few kills landed to test anything";
  std::printf("%d kills, %d inside a save (a temporary left behind); %d aimed at a save's start, %d of those inside\n",
              kills, in_save, aimed, aimed_inside);
  EXPECT_GE(aimed_inside, 1) << "no kill aimed at a save landed inside it";
  auto a = weights(ref + "/model/model.pth.tar"), b = weights(run + "/model/model.pth.tar");
  ASSERT_EQ(a.size(), b.size());
  for (auto& kv : a) {
    ASSERT_TRUE(b.count(kv.first)) << kv.first;
    EXPECT_TRUE(torch::equal(kv.second, b[kv.first])) << kv.first << " differs after " << kills << " kills";
  }
  // The record of both runs: the same epoch and step.
  auto rec = [](const std::string& d) {
    auto bytes = io::read_file(d + "/model/train_state.json");
    return nlohmann::json::parse(bytes.begin(), bytes.end());
  };
  EXPECT_EQ(rec(ref)["step"], rec(run)["step"]);
  EXPECT_EQ(rec(run)["epoch"].get<int>(), 40);
}

TEST(TrainState, ResumeRefusesMismatchedForeignAndOldState) {
  const std::string dir = test::temp_dir("trainstate-bad");
  torch::manual_seed(1);
  torch::nn::Linear lin(4, 3);
  torch::optim::Adam opt(lin->parameters(), torch::optim::AdamOptions(1e-3));
  auto loss = lin->forward(torch::randn({2, 4})).sum();
  loss.backward();
  opt.step();
  auto save = [&](const std::string& p) { write_state_dict_file(p, state_dict(*lin)); };
  TrainPoint one;
  one.epoch = one.step = 1;
  save_train_state(dir, opt, one, save);
  const auto exp_avg = dynamic_cast<torch::optim::AdamParamState&>(*opt.state().begin()->second).exp_avg().clone();

  // Round trip: the moments and the RNG come back.
  const auto next = torch::rand({3});  // the first draw after the save; the RNG then moves on
  torch::nn::Linear lin2(4, 3);
  torch::optim::Adam opt2(lin2->parameters(), torch::optim::AdamOptions(1e-3));
  ResumeState rs = load_train_state(dir, opt2);
  EXPECT_EQ(rs.at.epoch, 1);
  EXPECT_EQ(rs.at.step, 1);
  EXPECT_TRUE(torch::equal(torch::rand({3}), next));
  ASSERT_EQ(opt2.state().size(), 2u);
  bool found = false;
  for (auto& kv : opt2.state()) {
    auto& s = dynamic_cast<torch::optim::AdamParamState&>(*kv.second);
    EXPECT_EQ(s.step(), 1);
    found = found || torch::equal(s.exp_avg(), exp_avg);
  }
  EXPECT_TRUE(found);

  auto error_of = [&](torch::optim::Optimizer& o) -> std::string {
    try {
      load_train_state(dir, o);
    } catch (const Error& e) {
      return e.what();
    }
    return "(no error)";
  };
  // Another optimizer kind, another model size.
  torch::optim::SGD sgd(lin->parameters(), torch::optim::SGDOptions(0.1));
  EXPECT_NE(error_of(sgd).find("saved with optimizer Adam"), std::string::npos);
  torch::nn::Linear big(4, 5);
  torch::nn::Linear extra(1, 1);
  auto ps = big->parameters();
  for (auto& p : extra->parameters()) ps.push_back(p);
  torch::optim::Adam opt3(ps, torch::optim::AdamOptions(1e-3));
  EXPECT_NE(error_of(opt3).find("this model has 4"), std::string::npos) << error_of(opt3);
  // A state file that is not the one the record names.
  auto bytes = io::read_file(dir + "/train_state.json");
  auto j = nlohmann::json::parse(bytes.begin(), bytes.end());
  const std::string state = dir + "/" + j["state"]["file"].get<std::string>();
  { std::ofstream(state, std::ios::app) << "x"; }
  const std::string e = error_of(opt2);
  EXPECT_NE(e.find(state), std::string::npos) << e;
  EXPECT_NE(e.find("does not match"), std::string::npos) << e;
  // A record pointing outside model/state/, and an old-format record.
  j["state"]["file"] = "../../etc/passwd";
  std::ofstream(dir + "/train_state.json") << j.dump();
  EXPECT_NE(error_of(opt2).find("outside model/state/"), std::string::npos) << error_of(opt2);
  std::ofstream(dir + "/train_state.json") << R"({"epoch": 3, "step": 9})";
  EXPECT_NE(error_of(opt2).find("older codetalker"), std::string::npos) << error_of(opt2);
  fs::remove(dir + "/train_state.json");
  EXPECT_NE(error_of(opt2).find("no training state"), std::string::npos);
}
