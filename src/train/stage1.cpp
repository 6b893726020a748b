#include "codetalker/train/stage1.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>

#include <nlohmann/json.hpp>

#include "codetalker/data/dataset.h"
#include "codetalker/io/error.h"
#include "codetalker/io/mesh.h"
#include "codetalker/io/npy.h"
#include "codetalker/models/state_dict.h"
#include "codetalker/progress.h"
#include "codetalker/train/common.h"

namespace fs = std::filesystem;

namespace codetalker {

torch::Tensor Stage1Objective::loss(VQAutoEncoder& m, const torch::Tensor& vertices, const torch::Tensor& tmpl,
                                    Stage1Losses* report) const {
  VQOutput out = m->forward(vertices, tmpl);
  auto rec = torch::l1_loss(out.recon, vertices);
  auto loss = rec + out.quant.loss * quant_loss_weight;
  if (laplacian_weight > 0) loss = loss + laplacian_weight * torch::l1_loss(laplacian(out.recon), laplacian(vertices));
  if (report) {
    report->loss = loss.item<double>();
    report->rec_loss = rec.item<double>();
    report->quant_loss = out.quant.loss.item<double>();
    report->perplexity = out.quant.perplexity.item<double>();
  }
  return loss;
}

torch::Tensor Stage1Objective::laplacian(const torch::Tensor& x) const {
  const auto s = x.sizes();
  auto v = x.reshape({s[0], s[1], -1, 3});
  auto sum = torch::zeros_like(v).index_add_(2, lap_dst, v.index_select(2, lap_src));
  return (v - sum * lap_inv_degree).reshape(s);
}

Stage1Objective Stage1Objective::from_config(const io::Config& cfg, int64_t in_dim) {
  Stage1Objective o;
  o.quant_loss_weight = cfg.get_double("quant_loss_weight", 1.0);
  o.laplacian_weight = cfg.get_double("laplacian_weight", 0.0);
  if (o.laplacian_weight <= 0) return o;
  const std::string path = cfg.get_string("laplacian_mesh", "");
  if (path.empty()) throw FormatError(cfg.source(), "laplacian_weight > 0 needs laplacian_mesh (a .ply/.obj with faces)");
  const io::Mesh mesh = io::read_mesh(path);
  if (mesh.num_vertices() * 3 != in_dim)
    throw FormatError(path, "has " + std::to_string(mesh.num_vertices()) + " vertices but in_dim is " +
                                std::to_string(in_dim) + " (laplacian_mesh of " + cfg.source() + ")");
  const auto nb = io::vertex_neighbours(mesh.faces, mesh.num_vertices());
  std::vector<int64_t> src, dst;
  std::vector<float> inv(nb.size(), 0.0f);
  for (size_t v = 0; v < nb.size(); ++v) {
    for (int32_t u : nb[v]) src.push_back(u), dst.push_back(static_cast<int64_t>(v));
    if (!nb[v].empty()) inv[v] = 1.0f / static_cast<float>(nb[v].size());
  }
  const auto n = static_cast<int64_t>(src.size());
  o.lap_src = torch::from_blob(src.data(), {n}, torch::kLong).clone();
  o.lap_dst = torch::from_blob(dst.data(), {n}, torch::kLong).clone();
  o.lap_inv_degree = torch::from_blob(inv.data(), {static_cast<int64_t>(inv.size()), 1}, torch::kFloat).clone();
  return o;
}

namespace {

// One dataset sample as (1, T, V*3) vertices and (1, V*3) template tensors. With
// quant_factor P the autoencoder codes windows of 2^P frames and its decoder
// restores a multiple of 2^P frames, so the sequence is cut to one (P = 0: as is);
// a sequence shorter than one window is an error naming the file.
std::pair<torch::Tensor, torch::Tensor> sample_tensors(const data::Dataset& ds, const data::Sample& s,
                                                       const VQConfig& c) {
  auto v = to_tensor(ds.load_vertices(s)).unsqueeze(0);
  const int64_t window = int64_t(1) << c.quant_factor, frames = v.size(1);
  if (frames < window)
    throw FormatError(s.vertices_file, std::to_string(frames) + " frames, shorter than the temporal window of " +
                                           std::to_string(window) + " frames that quant_factor " +
                                           std::to_string(c.quant_factor) + " needs");
  if (frames % window) v = v.slice(1, 0, frames - frames % window);
  auto t = to_tensor(ds.template_of(s.subject)).unsqueeze(0);
  return {v, t};
}

void check_vertex_dim(const data::Dataset& ds, const VQConfig& c, const std::string& source) {
  if (ds.vertex_dim() != c.in_dim)
    throw FormatError(source, "in_dim is " + std::to_string(c.in_dim) + " but the dataset templates have " +
                                  std::to_string(ds.vertex_dim()) + " values (V*3)");
}

}  // namespace

std::unique_ptr<torch::optim::Optimizer> make_optimizer(const io::Config& cfg, torch::nn::Module& m) {
  std::vector<torch::Tensor> params;
  for (auto& p : m.parameters())
    if (p.requires_grad()) params.push_back(p);
  const double lr = cfg.get_double("base_lr");
  if (cfg.get_bool("use_sgd", false))
    return std::make_unique<torch::optim::SGD>(
        params, torch::optim::SGDOptions(lr).momentum(cfg.get_double("momentum")).weight_decay(cfg.get_double("weight_decay")));
  return std::make_unique<torch::optim::AdamW>(params, torch::optim::AdamWOptions(lr).weight_decay(0.01));
}

void train_stage1(const io::Config& cfg, const RunOptions& opts) {
  const VQConfig vc = vq_config_from(cfg);
  data::Dataset ds(dataset_spec_from(cfg));
  check_vertex_dim(ds, vc, cfg.source());
  const auto& train = ds.samples(data::Split::Train);
  if (train.empty()) throw FormatError(ds.spec().data_root, "no training sequences found for train_subjects");

  torch::manual_seed(static_cast<uint64_t>(cfg.get_int("manual_seed", 131)));
  VQAutoEncoder model(vc);
  if (cfg.get_bool("zero_init_output", false)) {
    // Not in the released recipe (default off): the output layer starts at zero, so the decoder
    // starts at the template, and a coordinate whose displacement is 0 in every training frame
    // gets an L1 gradient of exactly 0 (sign(0)) and stays at the template (models/README.md).
    torch::NoGradGuard ng;
    const auto& out = model->decoder->output();
    out->weight.zero_();
    if (out->bias.defined()) out->bias.zero_();
  }
  if (cfg.has("weight") && !cfg.is_null("weight") && !cfg.get_string("weight").empty())
    load_state_dict(*model, read_state_dict_file(cfg.get_string("weight")), cfg.get_string("weight"));
  auto optimizer = make_optimizer(cfg, *model);
  const Stage1Objective objective = Stage1Objective::from_config(cfg, vc.in_dim);

  TrainLoop loop(cfg, opts.quiet, opts.dist);
  loop.resume_if_asked(*model, *optimizer);
  loop.run(
      *model, *optimizer, static_cast<int64_t>(train.size()),
      [&](int64_t i, StepLog& log) {
        auto [v, t] = sample_tensors(ds, train[static_cast<size_t>(i)], vc);
        Stage1Losses l;
        auto loss = objective.loss(model, v, t, &l);
        log = {{"loss", l.loss}, {"rec_loss", l.rec_loss}, {"quant_loss", l.quant_loss}, {"perplexity", l.perplexity}};
        return loss;
      },
      [&](int64_t rank, int64_t world, ValidationSums& out) {
        const auto& val = ds.samples(data::Split::Val);
        torch::NoGradGuard ng;
        Stage1Losses sum;
        for (size_t i = static_cast<size_t>(rank); i < val.size(); i += static_cast<size_t>(world)) {
          auto [v, t] = sample_tensors(ds, val[i], vc);
          Stage1Losses l;
          objective.loss(model, v, t, &l);
          sum.loss += l.loss, sum.rec_loss += l.rec_loss, sum.quant_loss += l.quant_loss;
          ++out.items;
        }
        out.sums = {{"loss", sum.loss}, {"rec_loss", sum.rec_loss}, {"quant_loss", sum.quant_loss}};
        out.items_name = "sequences";
      },
      [&](const std::string& path) { write_state_dict_file(path, state_dict(*model)); });
}

ReconstructionReport test_stage1(const io::Config& cfg, const RunOptions& opts) {
  const VQConfig vc = vq_config_from(cfg);
  const std::string model_path = cfg.get_string("model_path", "");
  const std::string out_dir = cfg.get_string("save_folder", "");
  if (model_path.empty()) throw FormatError(cfg.source(), "test needs model_path (pass: model_path FILE)");
  if (out_dir.empty()) throw FormatError(cfg.source(), "test needs save_folder (pass: save_folder DIR)");
  data::Dataset ds(dataset_spec_from(cfg));
  check_vertex_dim(ds, vc, cfg.source());
  VQAutoEncoder model = load_vq_autoencoder(vc, model_path);
  model->eval();
  torch::NoGradGuard ng;
  fs::create_directories(fs::path(out_dir) / "npy");
  fs::remove(fs::path(out_dir) / eval::kTestManifestFile);  // written again once every output is
  const auto& test = ds.samples(data::Split::Test);
  eval::TestManifest manifest = test_manifest_for(ds, 1);
  manifest.frame_window = int64_t(1) << vc.quant_factor;  // sample_tensors' cut
  ReconstructionReport r;
  double l1 = 0, se = 0, l2 = 0;
  Progress progress("test", static_cast<int64_t>(test.size()), "seq", opts.quiet);
  for (size_t i = 0; i < test.size(); ++i) {
    auto [v, t] = sample_tensors(ds, test[i], vc);
    auto recon = model->forward(v, t).recon.squeeze(0);
    io::write_npy((fs::path(out_dir) / "npy" / (test[i].stem + ".npy")).string(), from_tensor(recon));
    manifest.sequences.push_back({test[i].stem, {}});
    auto d = recon - v.squeeze(0);
    l1 += d.abs().sum().item<double>();
    se += d.pow(2).sum().item<double>();
    l2 += d.view({d.size(0), -1, 3}).norm(2, -1).sum().item<double>();
    r.frames += d.size(0);
    r.sequences += 1;
    progress.update(static_cast<int64_t>(i + 1));
  }
  progress.finish();
  eval::write_test_manifest(out_dir, manifest);
  if (r.frames) {
    const double coords = static_cast<double>(r.frames) * static_cast<double>(vc.in_dim);
    r.l1 = l1 / coords;
    r.mse = se / coords;
    r.vertex_l2 = l2 / (coords / 3);
  }
  return r;
}

}  // namespace codetalker

namespace codetalker {

torch::Tensor reconstruct_sequence(VQAutoEncoder& m, const torch::Tensor& vertices, const torch::Tensor& tmpl,
                                   torch::Tensor* codes) {
  const auto& c = m->config();
  if (vertices.dim() != 2 || vertices.size(1) != c.in_dim)
    throw Error("vertices must be (T, " + std::to_string(c.in_dim) + "), got " + c10::str(vertices.sizes()));
  if (vertices.size(0) == 0) throw Error("vertices: empty sequence (0 frames)");
  if (!torch::isfinite(vertices).all().item<bool>()) throw Error("vertices contain NaN or infinite values");
  if (tmpl.numel() != c.in_dim)
    throw Error("template has " + std::to_string(tmpl.numel()) + " values, the model expects " + std::to_string(c.in_dim));
  m->eval();
  torch::NoGradGuard ng;
  VQOutput out = m->forward(vertices.unsqueeze(0).to(torch::kFloat), tmpl.reshape({1, -1}).to(torch::kFloat));
  if (codes) *codes = out.quant.indices.reshape({-1, c.face_quan_num});
  return out.recon.squeeze(0);
}

}  // namespace codetalker

namespace codetalker {

std::vector<int64_t> collect_code_indices(const io::Config& cfg, const std::string& checkpoint, data::Split split,
                                          bool quiet) {
  const VQConfig vc = vq_config_from(cfg);
  data::Dataset ds(dataset_spec_from(cfg));
  check_vertex_dim(ds, vc, cfg.source());
  VQAutoEncoder model = load_vq_autoencoder(vc, checkpoint);
  model->eval();
  torch::NoGradGuard ng;
  const auto& samples = ds.samples(split);
  if (samples.empty())
    throw FormatError(ds.spec().data_root, std::string("no sequences in the ") + data::split_name(split) + " split");
  std::vector<int64_t> out;
  Progress progress("encode", static_cast<int64_t>(samples.size()), "seq", quiet);
  for (const auto& s : samples) {
    auto [v, t] = sample_tensors(ds, s, vc);
    auto idx = model->encode(v - t.unsqueeze(1)).indices.contiguous();
    out.insert(out.end(), idx.data_ptr<int64_t>(), idx.data_ptr<int64_t>() + idx.numel());
    progress.step();
  }
  progress.finish();
  return out;
}

}  // namespace codetalker
