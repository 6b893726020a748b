// The training state as one consistent unit (train_state.h): a run SIGKILLed at random
// moments (every third one as a save begins) and resumed each time ends with the weights
// of an uninterrupted run, and no file under a final name is ever incomplete; the resume
// reader refuses mismatched or foreign state with an error naming the file.
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/inotify.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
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
                     "0", "save_freq", "1", "eval_freq", "5", "print_freq", "1000"});
  if (!resume.empty()) o.insert(o.end(), {"resume", resume});
  a.insert(a.end(), o.begin(), o.end());
  return a;
}

pid_t spawn(const std::vector<std::string>& args) {
  const pid_t pid = fork();
  if (pid == 0) {
    std::vector<char*> argv;
    for (const auto& s : args) argv.push_back(const_cast<char*>(s.c_str()));
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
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
// record parses and names files that exist. Returns whether a temporary was left (the kill
// landed inside a save).
bool expect_complete(const std::string& model, int kill) {
  bool in_save = false;
  if (!fs::exists(model)) return in_save;
  for (const auto& e : fs::recursive_directory_iterator(model)) {
    if (!e.is_regular_file()) continue;
    const std::string p = e.path().string(), name = e.path().filename().string();
    if (is_temporary(name)) {
      in_save = true;
      continue;
    }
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
  return in_save;
}

// SIGKILLs `pid` the moment a temporary file is created in one of `dirs` (a save has begun:
// the kill lands while it is written or fsynced), or after `timeout_s`. Returns whether a
// save start triggered it.
bool kill_when_a_save_starts(pid_t pid, const std::vector<std::string>& dirs, double timeout_s) {
  const int fd = inotify_init1(IN_NONBLOCK | IN_CLOEXEC);
  for (const auto& d : dirs)
    if (fd >= 0 && fs::is_directory(d)) inotify_add_watch(fd, d.c_str(), IN_CREATE);
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  bool started = false;
  alignas(inotify_event) char buf[4096];
  while (fd >= 0 && !started && std::chrono::steady_clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 5) <= 0) continue;
    const ssize_t n = ::read(fd, buf, sizeof buf);
    for (ssize_t off = 0; off < n;) {
      const auto* ev = reinterpret_cast<const inotify_event*>(buf + off);
      if (ev->len && is_temporary(ev->name)) started = true;
      off += ssize_t(sizeof(inotify_event) + ev->len);
    }
  }
  ::kill(pid, SIGKILL);
  if (fd >= 0) ::close(fd);
  return started;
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
  std::uniform_real_distribution<double> when(0.05, 1.0);
  int kills = 0, launches = 0, in_save = 0, aimed = 0;
  for (; launches < 40; ++launches) {
    const bool resumable = fs::exists(run + "/model/train_state.json");
    const pid_t pid = spawn(train_args(root, run, resumable ? run + "/model/model.pth.tar" : ""));
    if (kills < 10) {
      if (resumable && kills % 3 == 2) {
        // Every third kill aimed at a save: the moment it creates its first temporary.
        aimed += kill_when_a_save_starts(pid, {run + "/model", run + "/model/state"}, full_s) ? 1 : 0;
      } else {
        // A random moment in the run (the process start included, so saves and steps both get hit).
        std::this_thread::sleep_for(std::chrono::duration<double>(when(rng) * full_s * 0.5));
        ::kill(pid, SIGKILL);
      }
      const int rc = wait_exit(pid);
      if (rc == -SIGKILL) {
        ++kills;
        in_save += expect_complete(run + "/model", kills) ? 1 : 0;
        continue;
      }
      ASSERT_EQ(rc, 0) << "launch " << launches;
      break;  // it finished before the kill
    }
    ASSERT_EQ(wait_exit(pid), 0) << "launch " << launches;
    break;
  }
  EXPECT_GE(kills, 8) << "too few kills landed to test anything";
  std::printf("%d kills, %d aimed at a save's start, %d of them inside a save (a temporary left behind)\n", kills,
              aimed, in_save);
  EXPECT_GE(in_save, 1) << "no kill landed inside a save";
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
  save_train_state(dir, opt, {1, 1}, save);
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
