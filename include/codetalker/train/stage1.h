// Stage I training, testing and single-sequence reconstruction (the released
// train_vq.py / test_vq.py recipe).
#pragma once

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

#include <memory>
#include <string>

#include "codetalker/data/dataset.h"
#include "codetalker/io/config.h"
#include "codetalker/models/load.h"
#include "codetalker/models/vq_autoencoder.h"

namespace codetalker {


struct Stage1Losses {
  double loss = 0, rec_loss = 0, quant_loss = 0, perplexity = 0;
};

// Forward + loss of one sample: L1(recon, M) + quant_loss_weight · quant_loss
// [+ laplacian_weight · L1(L recon, L M), L the mesh's uniform graph Laplacian
// (x_v minus the mean of its neighbours): an option, off in the released recipe,
// that keeps the decoded displacement as smooth over the skin as the data's].
struct Stage1Objective {
  double quant_loss_weight = 1.0;
  double laplacian_weight = 0.0;
  torch::Tensor lap_src, lap_dst, lap_inv_degree;  // edge lists (both directions) and 1/degree, (V, 1)
  // quant_loss_weight, laplacian_weight and laplacian_mesh (the mesh whose edges define L;
  // needed when laplacian_weight > 0, its V*3 must be in_dim) from the config.
  static Stage1Objective from_config(const io::Config& cfg, int64_t in_dim);
  // (B, T, V*3) -> (B, T, V*3): x_v - mean of x over v's neighbours.
  torch::Tensor laplacian(const torch::Tensor& x) const;
  torch::Tensor loss(VQAutoEncoder& m, const torch::Tensor& vertices, const torch::Tensor& tmpl,
                     Stage1Losses* report) const;
};

// The released optimiser: AdamW(lr) with PyTorch's default weight decay 0.01,
// or SGD(lr, momentum, weight_decay) when use_sgd.
std::unique_ptr<torch::optim::Optimizer> make_optimizer(const io::Config& cfg, torch::nn::Module& m);

class Distributed;

struct RunOptions {
  RunOptions(bool q = false, std::shared_ptr<Distributed> d = nullptr) : quiet(q), dist(std::move(d)) {}
  bool quiet = false;
  std::shared_ptr<Distributed> dist;  // a rank of a data-parallel run (distributed.h); null: one process
};

// `codetalker train` for stage I: epochs, StepLR, validation every eval_freq,
// <save_path>/model/model.pth.tar every save_freq epochs (atomic), JSON-lines log
// in <save_path>/train_log.jsonl, resume/weight/max_steps. `zero_init_output: True` (not in
// the released recipe, default False) starts the decoder's output layer (vertice_map_reverse)
// at zero, so a coordinate that never moves in the data stays exactly at the template.
void train_stage1(const io::Config& cfg, const RunOptions& opts);

// `codetalker test` for stage I: <save_folder>/npy/<stem>.npy reconstructions of the
// test split, returns the mean L1 error and prints the summary.
struct ReconstructionReport {
  int64_t sequences = 0, frames = 0;
  double l1 = 0;          // mean |recon − gt| over all coordinates (the training loss)
  double mse = 0;         // mean (recon − gt)² over all coordinates
  double vertex_l2 = 0;   // mean over frames and vertices of ‖recon − gt‖₂
};
ReconstructionReport test_stage1(const io::Config& cfg, const RunOptions& opts);

}  // namespace codetalker

namespace codetalker {

// One sequence through the autoencoder in eval mode: vertices (T, V*3), template
// (V*3) → reconstruction (T, V*3); `codes` (T, H) int64 when asked.
torch::Tensor reconstruct_sequence(VQAutoEncoder& m, const torch::Tensor& vertices, const torch::Tensor& tmpl,
                                   torch::Tensor* codes = nullptr);

// Code indices the model assigns to every frame of a dataset split (for codebook
// usage statistics): all H codes of all frames, in order.
std::vector<int64_t> collect_code_indices(const io::Config& cfg, const std::string& checkpoint, data::Split split,
                                          bool quiet);

}  // namespace codetalker
