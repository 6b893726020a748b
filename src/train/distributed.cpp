#include "codetalker/train/distributed.h"

// Debian's LibTorch is built with Gloo; its c10d header only declares the class with this.
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO 1
#endif
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <torch/cuda.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <thread>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"

extern char** environ;

namespace fs = std::filesystem;

namespace codetalker {

void check_backend(const DistOptions& opts) {
  if (opts.backend == "gloo") return;
  if (opts.backend == "nccl") {
    if (!torch::cuda::is_available())
      throw Error("--backend nccl needs CUDA GPUs and a LibTorch built with CUDA and NCCL; this LibTorch sees no "
                  "CUDA device (use --backend gloo on CPUs)");
    throw Error("--backend nccl: this build trains on the CPU (the models are not moved to the GPU); use --backend gloo");
  }
  throw Error("unknown --backend '" + opts.backend + "' (expected gloo or nccl)");
}

namespace {

std::string env_or(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::string(v) : fallback;
}

int64_t env_int(const char* name, int64_t lo, int64_t hi) {
  const char* v = std::getenv(name);
  if (!v || !*v)
    throw Error(std::string("environment: ") + name +
                " is not set (a data-parallel worker needs MASTER_ADDR, MASTER_PORT, RANK and WORLD_SIZE, as torchrun "
                "sets them)");
  char* end = nullptr;
  errno = 0;
  const long long x = std::strtoll(v, &end, 10);
  if (errno || *end || x < lo || x > hi)
    throw Error(std::string("environment: ") + name + "='" + v + "' is not an integer in [" + std::to_string(lo) +
                ", " + std::to_string(hi) + "]");
  return x;
}

std::string message_of(const std::exception& e) {
  if (auto* c = dynamic_cast<const c10::Error*>(&e)) return c->what_without_backtrace();
  return e.what();
}

bool is_loopback(const std::string& host) { return host == "localhost" || host.rfind("127.", 0) == 0 || host == "::1"; }

}  // namespace

struct Distributed::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> pg;
  double timeout_s = 0;
  int rank = 0, world = 1;

  [[noreturn]] void fail(const std::string& what, const std::string& why) const {
    throw Error("rank " + std::to_string(rank) + " of " + std::to_string(world) + ": " + what +
                " failed (a worker exited, or did not answer within --dist-timeout " +
                std::to_string(static_cast<long long>(timeout_s)) + " s): " + why);
  }
  template <class F>
  void run(const std::string& what, F&& start) const {
    try {
      c10::intrusive_ptr<c10d::Work> w = start();
      w->wait();
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      fail(what, message_of(e));
    }
  }
  void allreduce(torch::Tensor& t, const std::string& what) const {
    std::vector<torch::Tensor> v{t};
    run(what, [&] { return pg->allreduce(v); });
  }
  void broadcast(torch::Tensor& t, const std::string& what) const {
    std::vector<torch::Tensor> v{t};
    run(what, [&] { return pg->broadcast(v); });
  }
  // Tensors of one dtype in buckets of at most `bytes`: each flattened, passed to `op`
  // (in flight together), and copied back.
  void bucketed(const std::vector<torch::Tensor>& ts, int64_t bytes,
                  const std::function<c10::intrusive_ptr<c10d::Work>(std::vector<torch::Tensor>&)>& op,
                  const std::string& what) const {
    std::vector<std::vector<size_t>> groups;
    int64_t in_group = 0;
    for (size_t i = 0; i < ts.size(); ++i) {
      const int64_t b = ts[i].numel() * static_cast<int64_t>(ts[i].element_size());
      if (groups.empty() || (in_group + b > bytes && in_group > 0) || ts[i].scalar_type() != ts[groups.back()[0]].scalar_type()) {
        groups.emplace_back();
        in_group = 0;
      }
      groups.back().push_back(i);
      in_group += b;
    }
    std::vector<std::vector<torch::Tensor>> flats(groups.size());
    std::vector<c10::intrusive_ptr<c10d::Work>> works;
    try {
      for (size_t g = 0; g < groups.size(); ++g) {
        std::vector<torch::Tensor> parts;
        for (size_t i : groups[g]) parts.push_back(ts[i].reshape({-1}));
        flats[g] = {torch::cat(parts)};
        works.push_back(op(flats[g]));
      }
      for (auto& w : works) w->wait();
    } catch (const std::exception& e) {
      fail(what, message_of(e));
    }
    torch::NoGradGuard ng;
    for (size_t g = 0; g < groups.size(); ++g) {
      int64_t off = 0;
      for (size_t i : groups[g]) {
        const int64_t k = ts[i].numel();
        ts[i].copy_(flats[g][0].narrow(0, off, k).view(ts[i].sizes()));
        off += k;
      }
    }
  }
};

Distributed::Distributed(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {
  rank_ = impl_->rank;
  world_ = impl_->world;
}

Distributed::~Distributed() = default;

std::shared_ptr<Distributed> Distributed::from_env(const DistOptions& opts) {
  check_backend(opts);
  const char* ws = std::getenv("WORLD_SIZE");
  if (!ws || !*ws) return nullptr;
  const int64_t world = env_int("WORLD_SIZE", 1, 1 << 16);
  if (world == 1) return nullptr;
  auto impl = std::make_unique<Impl>();
  impl->world = static_cast<int>(world);
  impl->rank = static_cast<int>(env_int("RANK", 0, world - 1));
  impl->timeout_s = opts.timeout_s;
  const int local_rank = std::getenv("LOCAL_RANK") ? static_cast<int>(env_int("LOCAL_RANK", 0, world - 1)) : impl->rank;
  const std::string addr = env_or("MASTER_ADDR", "");
  if (addr.empty()) throw Error("environment: MASTER_ADDR is not set (the address of rank 0's machine)");
  const auto port = static_cast<uint16_t>(env_int("MASTER_PORT", 1, 65535));
  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(opts.timeout_s * 1000));
  // torchrun's agent hosts the store itself and tells its workers so; they join it as clients
  // under the prefix torch.distributed uses for them.
  const bool agent_store = env_or("TORCHELASTIC_USE_AGENT_STORE", "") == "True";
  const std::string where = addr + ":" + std::to_string(port);
  try {
    c10d::TCPStoreOptions so;
    so.port = port;
    so.isServer = !agent_store && impl->rank == 0;
    so.numWorkers = static_cast<size_t>(world);
    so.waitWorkers = !agent_store;
    so.timeout = timeout;
    c10::intrusive_ptr<c10d::Store> store = c10::make_intrusive<c10d::TCPStore>(addr, so);
    if (agent_store)
      store = c10::make_intrusive<c10d::PrefixStore>(
          "/worker/attempt_" + env_or("TORCHELASTIC_RESTART_COUNT", "0"), store);
    impl->store = store;
  } catch (const std::exception& e) {
    throw Error("rank " + std::to_string(impl->rank) + " of " + std::to_string(world) + ": rendezvous at " + where +
                " failed within " + std::to_string(static_cast<long long>(opts.timeout_s)) + " s: " + message_of(e));
  }
  try {
    auto go = c10d::ProcessGroupGloo::Options::create(timeout);
    const std::string ifname = env_or("GLOO_SOCKET_IFNAME", "");
    if (!ifname.empty()) go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    else if (is_loopback(addr)) go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    else go->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    go->threads = 2;
    impl->pg = c10::make_intrusive<c10d::ProcessGroupGloo>(impl->store, impl->rank, static_cast<int>(world), go);
  } catch (const std::exception& e) {
    throw Error("rank " + std::to_string(impl->rank) + " of " + std::to_string(world) +
                ": creating the Gloo process group (store " + where + ") failed: " + message_of(e));
  }
  std::shared_ptr<Distributed> d(new Distributed(std::move(impl)));
  d->local_rank_ = local_rank;
  return d;
}

void Distributed::broadcast_module(torch::nn::Module& m) {
  std::vector<torch::Tensor> ts;
  for (auto& p : m.parameters()) ts.push_back(p);
  for (auto& b : m.buffers()) ts.push_back(b);
  std::stable_sort(ts.begin(), ts.end(),
                   [](const torch::Tensor& a, const torch::Tensor& b) { return a.scalar_type() < b.scalar_type(); });
  impl_->bucketed(ts, 25 << 20, [&](std::vector<torch::Tensor>& v) { return impl_->pg->broadcast(v); },
                  "broadcasting rank 0's initial weights");
}

void Distributed::allreduce_gradients(const std::vector<torch::Tensor>& params, int64_t bucket_bytes) {
  const auto t0 = std::chrono::steady_clock::now();
  // Which parameters have a gradient on some rank (Adam skips those with none anywhere).
  auto has = torch::zeros({static_cast<int64_t>(params.size())}, torch::kFloat);
  auto* h = has.data_ptr<float>();
  for (size_t i = 0; i < params.size(); ++i) h[i] = params[i].grad().defined() ? 1.f : 0.f;
  impl_->allreduce(has, "all-reducing which parameters have gradients");
  std::vector<torch::Tensor> grads;
  for (size_t i = 0; i < params.size(); ++i) {
    if (h[i] == 0) continue;
    auto p = params[i];
    if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
    grads.push_back(p.grad());
  }
  impl_->bucketed(grads, bucket_bytes, [&](std::vector<torch::Tensor>& v) { return impl_->pg->allreduce(v); },
                  "all-reducing gradients");
  sync_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void Distributed::allreduce_sums(std::map<std::string, double>& values) {
  // Rank 0's names, '\n'-separated, to every rank.
  std::string names;
  if (rank_ == 0)
    for (const auto& kv : values) names += kv.first + "\n";
  auto len = torch::tensor({static_cast<int64_t>(names.size())}, torch::kLong);
  impl_->broadcast(len, "broadcasting logged value names");
  auto bytes = torch::zeros({len.item<int64_t>()}, torch::kUInt8);
  if (rank_ == 0 && !names.empty()) std::memcpy(bytes.data_ptr<uint8_t>(), names.data(), names.size());
  if (bytes.numel()) impl_->broadcast(bytes, "broadcasting logged value names");
  names.assign(reinterpret_cast<const char*>(bytes.data_ptr<uint8_t>()), static_cast<size_t>(bytes.numel()));
  std::vector<std::string> keys;
  for (size_t a = 0, b; a < names.size(); a = b + 1) {
    b = names.find('\n', a);
    keys.push_back(names.substr(a, b - a));
  }
  auto v = torch::zeros({static_cast<int64_t>(keys.size())}, torch::kDouble);
  for (size_t i = 0; i < keys.size(); ++i) {
    auto it = values.find(keys[i]);
    if (it != values.end()) v.data_ptr<double>()[i] = it->second;
  }
  if (v.numel()) impl_->allreduce(v, "all-reducing logged values");
  values.clear();
  for (size_t i = 0; i < keys.size(); ++i) values[keys[i]] = v.data_ptr<double>()[i];
}

void Distributed::barrier() {
  impl_->run("the barrier", [&] { return impl_->pg->barrier(); });
}

// ---- the local launcher ----

namespace {

uint16_t free_loopback_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  if (s < 0) throw Error(std::string("launcher: socket: ") + std::strerror(errno));
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t n = sizeof a;
  if (::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) || ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n)) {
    const int err = errno;
    ::close(s);
    throw Error(std::string("launcher: no free port on 127.0.0.1: ") + std::strerror(err));
  }
  ::close(s);
  return ntohs(a.sin_port);
}

std::string read_message(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return "";
  auto b = io::read_file(path, 1 << 16);
  std::string s(b.begin(), b.end());
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

std::string describe(int status) {
  if (WIFEXITED(status)) return "exit code " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return std::string("killed by signal ") + std::to_string(WTERMSIG(status)) + " (" +
                                  strsignal(WTERMSIG(status)) + ")";
  return "status " + std::to_string(status);
}

}  // namespace

int launch_local_workers(const std::vector<std::string>& argv, const LaunchOptions& opts) {
  if (opts.nproc < 1) throw Error("--nproc must be at least 1, got " + std::to_string(opts.nproc));
  if (argv.empty()) throw Error("launcher: no command");
  const uint16_t port = free_loopback_port();
  char tmpl[] = "/tmp/codetalker-launch-XXXXXX";
  if (!::mkdtemp(tmpl)) throw Error(std::string("launcher: mkdtemp: ") + std::strerror(errno));
  const std::string dir = tmpl;
  auto err_file = [&](int r) { return dir + "/rank" + std::to_string(r) + ".error"; };

  // Everything the children need is built before fork (the child only calls execve).
  static const char* const ours[] = {"MASTER_ADDR=", "MASTER_PORT=", "RANK=", "LOCAL_RANK=", "WORLD_SIZE=",
                                     "LOCAL_WORLD_SIZE=", "CODETALKER_WORKER_ERROR_FILE=",
                                     "TORCHELASTIC_USE_AGENT_STORE="};
  std::vector<std::string> base_env;
  for (char** e = environ; *e; ++e) {
    bool skip = false;
    for (const char* o : ours) skip |= std::strncmp(*e, o, std::strlen(o)) == 0;
    if (!skip) base_env.emplace_back(*e);
  }
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  std::vector<std::vector<std::string>> envs(static_cast<size_t>(opts.nproc));
  std::vector<std::vector<char*>> envps(envs.size());
  for (int r = 0; r < opts.nproc; ++r) {
    auto& e = envs[static_cast<size_t>(r)];
    e = base_env;
    e.push_back("MASTER_ADDR=127.0.0.1");
    e.push_back("MASTER_PORT=" + std::to_string(port));
    e.push_back("RANK=" + std::to_string(r));
    e.push_back("LOCAL_RANK=" + std::to_string(r));
    e.push_back("WORLD_SIZE=" + std::to_string(opts.nproc));
    e.push_back("LOCAL_WORLD_SIZE=" + std::to_string(opts.nproc));
    e.push_back("CODETALKER_WORKER_ERROR_FILE=" + err_file(r));
    for (auto& s : e) envps[static_cast<size_t>(r)].push_back(const_cast<char*>(s.c_str()));
    envps[static_cast<size_t>(r)].push_back(nullptr);
  }

  std::vector<pid_t> pids(static_cast<size_t>(opts.nproc), -1);
  const pid_t parent = ::getpid();
  for (int r = 0; r < opts.nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid < 0) {
      for (pid_t p : pids)
        if (p > 0) ::kill(p, SIGKILL);
      throw Error(std::string("launcher: fork: ") + std::strerror(errno));
    }
    if (pid == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGTERM);  // the launcher gone: so are its workers
      if (::getppid() != parent) ::_exit(1);
      ::execve(args[0], args.data(), envps[static_cast<size_t>(r)].data());
      ::_exit(127);
    }
    pids[static_cast<size_t>(r)] = pid;
  }

  int running = opts.nproc, failed = -1, failed_status = 0;
  std::chrono::steady_clock::time_point stop_at{};
  bool killed = false;
  while (running > 0) {
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid > 0) {
      for (int r = 0; r < opts.nproc; ++r) {
        if (pids[static_cast<size_t>(r)] != pid) continue;
        pids[static_cast<size_t>(r)] = -1;
        --running;
        const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
        if (!ok && failed < 0) {
          failed = r;
          failed_status = status;
          for (pid_t p : pids)
            if (p > 0) ::kill(p, SIGTERM);
          stop_at = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int64_t>(opts.kill_grace_s * 1000));
        }
      }
      continue;
    }
    if (pid < 0 && errno != EINTR) break;
    if (failed >= 0 && !killed && std::chrono::steady_clock::now() >= stop_at) {
      for (pid_t p : pids)
        if (p > 0) ::kill(p, SIGKILL);
      killed = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  std::string message;
  if (failed >= 0) message = read_message(err_file(failed));
  std::error_code ec;
  fs::remove_all(dir, ec);
  if (failed < 0) return 0;
  throw Error("worker rank " + std::to_string(failed) + " of " + std::to_string(opts.nproc) + " failed (" +
              describe(failed_status) + ")" + (message.empty() ? std::string() : ": " + message) +
              "; the other workers were stopped");
}

void report_worker_error(const std::string& message) {
  const char* path = std::getenv("CODETALKER_WORKER_ERROR_FILE");
  if (!path || !*path) return;
  try {
    io::write_file_atomic(path, message.data(), message.size());
  } catch (const std::exception&) {
    // the launcher then reports the exit status alone
  }
}

}  // namespace codetalker
