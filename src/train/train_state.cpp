#include "codetalker/train/train_state.h"

#include <torch/torch.h>
#include <unistd.h>
#include <zlib.h>

#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>

#include <nlohmann/json.hpp>

#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "codetalker/models/state_dict.h"

namespace fs = std::filesystem;

namespace codetalker {

namespace {

constexpr const char* kFormat = "codetalker-train-state-1";

struct FileStamp {
  uint64_t bytes = 0;
  uint32_t crc32 = 0;
};

FileStamp stamp(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw FormatError(path, "cannot read the training state file");
  FileStamp s;
  uLong crc = crc32(0L, Z_NULL, 0);
  std::vector<unsigned char> buf(1 << 20);
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), f)) > 0) {
    crc = crc32(crc, buf.data(), static_cast<uInt>(n));
    s.bytes += n;
  }
  const bool err = std::ferror(f);
  std::fclose(f);
  if (err) throw FormatError(path, "read error");
  s.crc32 = static_cast<uint32_t>(crc);
  return s;
}

std::string optimizer_kind(const torch::optim::Optimizer& opt) {
  if (dynamic_cast<const torch::optim::AdamW*>(&opt)) return "AdamW";
  if (dynamic_cast<const torch::optim::Adam*>(&opt)) return "Adam";
  if (dynamic_cast<const torch::optim::SGD*>(&opt)) return "SGD";
  throw Error("training state: unsupported optimizer (Adam, AdamW or SGD)");
}

std::string state_key(const torch::Tensor& p) { return c10::guts::to_string(p.unsafeGetTensorImpl()); }

std::vector<torch::Tensor> all_params(const torch::optim::Optimizer& opt) {
  std::vector<torch::Tensor> ps;
  for (const auto& g : opt.param_groups())
    for (const auto& p : g.params()) ps.push_back(p);
  return ps;
}

// Adam and AdamW keep the same fields in different types.
template <class S>
void put_adam(NamedArrays& out, const std::string& k, const S& s) {
  out.emplace_back(k + ".step", from_tensor(torch::tensor({s.step()}, torch::kLong)));
  out.emplace_back(k + ".exp_avg", from_tensor(s.exp_avg()));
  out.emplace_back(k + ".exp_avg_sq", from_tensor(s.exp_avg_sq()));
  if (s.max_exp_avg_sq().defined()) out.emplace_back(k + ".max_exp_avg_sq", from_tensor(s.max_exp_avg_sq()));
}

std::string random_tag() {
  std::random_device rd;
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", static_cast<unsigned>(rd()));
  return buf;
}

}  // namespace

void save_train_state(const std::string& model_dir, const torch::optim::Optimizer& opt, const TrainPoint& at,
                      const std::function<void(const std::string&)>& save_model) {
  const fs::path dir(model_dir), sdir = dir / "state";
  fs::create_directories(sdir);
  io::remove_stale_temporaries(dir.string());  // left by a run killed mid-save
  io::remove_stale_temporaries(sdir.string());
  // Names unique per save: a save never rewrites a file the current record names.
  const std::string tag = std::to_string(at.step) + "-" + random_tag();
  const std::string ckpt_rel = "state/model-" + tag + ".pth.tar", state_rel = "state/optim-" + tag + ".pth";
  const std::string ckpt = (dir / ckpt_rel).string(), state = (dir / state_rel).string();
  save_model(ckpt);  // atomic and fsynced (write_state_dict_file)

  NamedArrays arrays;
  const auto params = all_params(opt);
  for (size_t i = 0; i < params.size(); ++i) {
    auto it = opt.state().find(state_key(params[i]));
    if (it == opt.state().end()) continue;  // not stepped yet
    const std::string k = "param." + std::to_string(i);
    if (auto* a = dynamic_cast<const torch::optim::AdamParamState*>(it->second.get())) put_adam(arrays, k, *a);
    else if (auto* w = dynamic_cast<const torch::optim::AdamWParamState*>(it->second.get())) put_adam(arrays, k, *w);
    else if (auto* s = dynamic_cast<const torch::optim::SGDParamState*>(it->second.get())) {
      if (s->momentum_buffer().defined()) arrays.emplace_back(k + ".momentum_buffer", from_tensor(s->momentum_buffer()));
    } else {
      throw Error("training state: unsupported optimizer state for parameter " + std::to_string(i));
    }
  }
  {
    at::Generator gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    arrays.emplace_back("rng.cpu", from_tensor(gen.get_state()));
  }
  write_state_dict_file(state, arrays, "");

  const FileStamp cs = stamp(ckpt), ss = stamp(state);
  const nlohmann::json rec = {{"format", kFormat},
                              {"epoch", at.epoch},
                              {"step", at.step},
                              {"epoch_position", at.epoch_position},
                              {"epoch_sums", at.epoch_sums},
                              {"epoch_count", at.epoch_count},
                              {"optimizer", optimizer_kind(opt)},
                              {"params", params.size()},
                              {"checkpoint", {{"file", ckpt_rel}, {"bytes", cs.bytes}, {"crc32", cs.crc32}}},
                              {"state", {{"file", state_rel}, {"bytes", ss.bytes}, {"crc32", ss.crc32}}}};
  const std::string text = rec.dump(1);
  io::write_file_atomic((dir / "train_state.json").string(), text.data(), text.size());  // the commit

  // The released name for the latest weights: a hard link (a copy where links are refused).
  const std::string final_ckpt = (dir / "model.pth.tar").string();
  std::string tmp;
  ::close(io::create_temporary_beside(final_ckpt, &tmp));
  fs::remove(tmp);
  std::error_code ec;
  fs::create_hard_link(ckpt, tmp, ec);
  if (ec) fs::copy_file(ckpt, tmp);
  io::commit_temporary(tmp, final_ckpt);

  // Older saves (only our own names) are no longer needed.
  for (const auto& e : fs::directory_iterator(sdir)) {
    const std::string name = e.path().filename().string(), rel = "state/" + name;
    const bool ours = (name.rfind("model-", 0) == 0 && name.size() > 14 && name.substr(name.size() - 8) == ".pth.tar") ||
                      (name.rfind("optim-", 0) == 0 && name.size() > 10 && name.substr(name.size() - 4) == ".pth");
    if (ours && rel != ckpt_rel && rel != state_rel) fs::remove(e.path(), ec);
  }
}

ResumeState load_train_state(const std::string& model_dir, torch::optim::Optimizer& opt) {
  const fs::path dir(model_dir);
  const std::string rec_path = (dir / "train_state.json").string();
  if (!fs::exists(rec_path))
    throw FormatError(rec_path, "no training state to resume from (written by codetalker train); use `weight` to "
                                "start from weights only");
  nlohmann::json rec;
  ResumeState r;
  std::string ckpt_rel, state_rel;
  FileStamp cs, ss;
  std::string kind;
  uint64_t nparams = 0;
  try {
    auto bytes = io::read_file(rec_path, 1 << 20);
    rec = nlohmann::json::parse(bytes.begin(), bytes.end());
    if (!rec.contains("format"))
      throw FormatError(rec_path, "written by an older codetalker (its train_state.pt is LibTorch's own archive, which "
                                  "is no longer loaded: not safe for a file one may have been sent); use `weight` to "
                                  "start from its weights");
    if (rec.at("format") != kFormat) throw FormatError(rec_path, "unknown format " + rec.at("format").dump());
    r.at.epoch = rec.at("epoch").get<int64_t>();
    r.at.step = rec.at("step").get<int64_t>();
    // Records written before a run could stop inside an epoch have none of these.
    r.at.epoch_position = rec.value("epoch_position", int64_t(0));
    if (rec.contains("epoch_sums")) r.at.epoch_sums = rec.at("epoch_sums").get<std::map<std::string, double>>();
    r.at.epoch_count = rec.value("epoch_count", int64_t(0));
    kind = rec.at("optimizer").get<std::string>();
    nparams = rec.at("params").get<uint64_t>();
    ckpt_rel = rec.at("checkpoint").at("file").get<std::string>();
    cs = {rec.at("checkpoint").at("bytes").get<uint64_t>(), rec.at("checkpoint").at("crc32").get<uint32_t>()};
    state_rel = rec.at("state").at("file").get<std::string>();
    ss = {rec.at("state").at("bytes").get<uint64_t>(), rec.at("state").at("crc32").get<uint32_t>()};
  } catch (const FormatError&) {
    throw;
  } catch (const std::exception& e) {
    throw FormatError(rec_path, std::string("malformed training state: ") + e.what());
  }
  if (r.at.epoch < 0 || r.at.step < 0 || r.at.epoch_position < 0 || r.at.epoch_count < 0)
    throw FormatError(rec_path, "negative epoch, step or position");
  for (const std::string* rel : {&ckpt_rel, &state_rel})
    if (rel->rfind("state/", 0) != 0 || rel->find("..") != std::string::npos || rel->find('\0') != std::string::npos)
      throw FormatError(rec_path, "state file outside model/state/: '" + *rel + "'");
  const std::string ckpt = (dir / ckpt_rel).string(), state = (dir / state_rel).string();
  for (auto [path, want] : {std::make_pair(ckpt, cs), std::make_pair(state, ss)}) {
    if (!fs::exists(path)) throw FormatError(path, "missing: the training state in " + rec_path + " names it");
    const FileStamp got = stamp(path);
    if (got.bytes != want.bytes || got.crc32 != want.crc32)
      throw FormatError(path, "does not match the training state in " + rec_path + " (size or CRC-32 differ)");
  }
  if (kind != optimizer_kind(opt))
    throw FormatError(rec_path, "saved with optimizer " + kind + ", this run uses " + optimizer_kind(opt));
  const auto params = all_params(opt);
  if (nparams != params.size())
    throw FormatError(rec_path, "saved for " + std::to_string(nparams) + " parameters, this model has " +
                                    std::to_string(params.size()));

  std::map<std::string, torch::Tensor> saved;
  for (auto& kv : read_state_dict_file(state)) saved[kv.first] = to_tensor(kv.second);
  auto take = [&](const std::string& key, const torch::Tensor& like) -> torch::Tensor {
    auto it = saved.find(key);
    if (it == saved.end()) return {};
    torch::Tensor t = it->second;
    saved.erase(it);
    if (like.defined() && t.sizes() != like.sizes())
      throw FormatError(state, key + " has shape " + c10::str(t.sizes()) + ", the parameter " + c10::str(like.sizes()));
    return like.defined() ? t.to(like.options()) : t;
  };
  opt.state().clear();
  for (size_t i = 0; i < params.size(); ++i) {
    const std::string k = "param." + std::to_string(i);
    const torch::Tensor& p = params[i];
    if (kind == "SGD") {
      auto m = take(k + ".momentum_buffer", p);
      if (m.defined()) {
        auto s = std::make_unique<torch::optim::SGDParamState>();
        s->momentum_buffer(m);
        opt.state()[state_key(p)] = std::move(s);
      }
      continue;
    }
    auto step = take(k + ".step", {});
    auto m1 = take(k + ".exp_avg", p), m2 = take(k + ".exp_avg_sq", p), mx = take(k + ".max_exp_avg_sq", p);
    if (!step.defined() && !m1.defined() && !m2.defined()) continue;  // not stepped when saved
    if (!step.defined() || !m1.defined() || !m2.defined() || step.numel() != 1)
      throw FormatError(state, k + ": incomplete " + kind + " state");
    auto fill = [&](auto s) {
      s->step(step.to(torch::kLong).item<int64_t>());
      s->exp_avg(m1);
      s->exp_avg_sq(m2);
      if (mx.defined()) s->max_exp_avg_sq(mx);
      opt.state()[state_key(p)] = std::move(s);
    };
    if (kind == "AdamW") fill(std::make_unique<torch::optim::AdamWParamState>());
    else fill(std::make_unique<torch::optim::AdamParamState>());
  }
  auto rng = take("rng.cpu", {});
  if (!rng.defined()) throw FormatError(state, "no RNG state (rng.cpu)");
  try {
    at::Generator gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    gen.set_state(rng.to(torch::kUInt8).contiguous());
  } catch (const std::exception& e) {
    throw FormatError(state, std::string("bad RNG state: ") + e.what());
  }
  if (!saved.empty()) throw FormatError(state, "unexpected entry '" + saved.begin()->first + "'");
  r.checkpoint = ckpt;
  return r;
}

}  // namespace codetalker
