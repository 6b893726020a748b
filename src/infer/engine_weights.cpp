// The engine's prepared weights (EngineWeights, engine.h): the folded feedback matrix, the
// stage-I expander conv as stacked taps, the loop's int8/float copies, the half-precision and
// packed copies the single-row products run on, made once per model and shared by sessions.
#include "codetalker/infer/engine.h"

#include <torch/torch.h>

#include <mutex>

#include "codetalker/infer/fold_cache.h"
#include "codetalker/io/error.h"
#include "codetalker/io/file.h"
#include "engine_internal.h"
#include "gemv.h"

namespace codetalker::infer {

using torch::Tensor;
using LoopMatrix = EngineWeights::LoopMatrix;

// vertice_map(vertice_map_reverse(h)) = (Wm·Wr)·h + (Wm·br + bm). The product runs in the
// weights' precision over blocks of kFoldBlock of the V*3 inner dimension, the block results
// summed in double: every entry is within γ_kFoldBlock·Σ|Wm||Wr| (γ_n = n·u/(1 − n·u), u the
// unit roundoff: 2⁻²⁴ for float32, so 1.5e-5 of the absolute-value product) of the exact
// product, plus the final rounding to float — the folded matrix is then rounded to float as
// before. (Folding in double throughout cost 0.7 s for VOCASET and 3 s for BIWI at every start.)
std::pair<Tensor, Tensor> folded_feedback(CodeTalker& m) {
  torch::NoGradGuard ng;
  const Tensor& wm = m->vertice_map->weight;
  auto out = m->autoencoder->decoder->output();
  const Tensor& wr = out->weight;
  const int64_t V3 = wm.size(1);
  auto acc = torch::zeros({wm.size(0), wr.size(1)}, wm.options().dtype(torch::kDouble));
  auto part = torch::empty({wm.size(0), wr.size(1)}, wm.options());
  auto b = m->vertice_map->bias.to(torch::kDouble);
  for (int64_t s = 0; s < V3; s += kFoldBlock) {
    const int64_t e = std::min(V3, s + kFoldBlock);
    auto wms = wm.slice(1, s, e);
    torch::mm_out(part, wms, wr.slice(0, s, e));
    acc.add_(part);  // promoted to double
    if (out->bias.defined()) b += torch::mv(wms.to(torch::kDouble), out->bias.slice(0, s, e).to(torch::kDouble));
  }
  return {acc.to(wm.dtype()), b.to(wm.dtype())};
}

Tensor conv_taps(const torch::nn::Conv1d& conv, int64_t D) {
  return conv->weight.permute({2, 0, 1}).reshape({-1, D}).contiguous();
}

torch::nn::Conv1d expander_conv(CodeTalker& m) {
  auto conv = std::dynamic_pointer_cast<torch::nn::Conv1dImpl>(m->autoencoder->decoder->expander_blocks().at(0)->ptr(0));
  if (!conv) throw Error("inference engine: unexpected stage-I expander layout");
  return torch::nn::Conv1d(conv);
}

namespace {

LoopMatrix loop_matrix(const Tensor& w, bool int8) {
  if (!int8) return {w.to(torch::kHalf).contiguous(), {}};
  auto wc = w.contiguous();
  LoopMatrix m{torch::empty(w.sizes(), w.options().dtype(torch::kChar)), torch::empty({w.size(0)}, w.options())};
  quantize_rows_int8(wc.data_ptr<float>(), w.size(0), w.size(1), m.data.data_ptr<int8_t>(), m.scale.data_ptr<float>());
  return m;
}

}  // namespace

std::shared_ptr<const EngineWeights> EngineWeights::prepare(CodeTalker& m, bool cached, const EngineOptions& opts) {
  torch::NoGradGuard ng;
  auto w = std::make_shared<EngineWeights>();
  w->model_id = m->feat_map->weight.data_ptr();
  w->model_ = m;
  if (!engine_supports(m->config())) return w;  // the reference path needs nothing
  std::tie(w->fold_w, w->fold_b) = cached_folded_feedback(m, default_cache_dir());
  if (cached) {
    if (opts.half_weights) w->loop_copies(opts.int8_weights);
    if (opts.bf16_products) w->bf16();
  }
  return w;
}

const EngineWeights::LoopCopies* EngineWeights::loop_copies(bool int8) const {
  std::call_once(copies_once_[int8], [this, int8] {
    if (!fold_w.defined()) return;
    const auto o = fold_w.options();
    if (!o.device().is_cpu() || o.dtype() != torch::kFloat || !gemv_kernels_available()) return;
    torch::NoGradGuard ng;
    CodeTalker m = model_;
    auto copy = [int8](const Tensor& t) { return loop_matrix(t, int8); };
    auto h = std::make_unique<LoopCopies>();
    for (auto& l : m->decoder_layers())
      h->cross.push_back({copy(l->self_attn->in_proj_weight), copy(l->self_attn->out_proj->weight),
                          copy(l->linear1->weight), copy(l->linear2->weight)});
    auto& dec = m->autoencoder->decoder;
    for (auto& p : dec->transformer()->layer_parts())
      h->s1.push_back({copy(p.attn->to_qkv->weight), copy(p.attn->to_out->weight), copy(p.mlp->l1->weight),
                       copy(p.mlp->l2->weight)});
    h->feat = copy(m->feat_map->weight);
    h->conv = copy(conv_taps(expander_conv(m), m->config().vq.hidden_size));
    h->emb = copy(dec->embedding()->weight);
    h->fold = copy(fold_w);
    copies_[int8] = std::move(h);
  });
  return copies_[int8].get();
}

const EngineWeights::LoopMatrix* EngineWeights::frame_copy(bool int8) const {
  std::call_once(frame_once_[int8], [this, int8] {
    if (!loop_copies(int8)) return;  // no kernels, or not float32 on the CPU
    torch::NoGradGuard ng;
    frame_[int8] = loop_matrix(model_->autoencoder->decoder->output()->weight, int8);
  });
  return frame_[int8].defined() ? &frame_[int8] : nullptr;
}

const nn::Bf16Weights* EngineWeights::bf16() const {
  std::call_once(bf16_once_, [this] {
    if (!fold_w.defined() || !nn::bf16_products_available()) return;
    const auto o = fold_w.options();
    if (!o.device().is_cpu() || o.dtype() != torch::kFloat) return;
    torch::NoGradGuard ng;
    auto w = std::make_unique<nn::Bf16Weights>();
    auto add_linears = [&](const torch::nn::Module& m) {
      for (const auto& sub : m.modules(/*include_self=*/true))
        if (auto* l = dynamic_cast<const torch::nn::LinearImpl*>(sub.get())) w->add(l->weight);
    };
    add_linears(*model_->audio_encoder);
    add_linears(*model_->audio_feature_map);
    add_linears(*model_->autoencoder->decoder);
    // The cross-attention fold (fold_memory_block): a stream folds the few rows of each block of
    // audio as it arrives, where float32 products of a few rows cost as much as many rows'.
    const int64_t F = model_->config().feature_dim;
    for (auto& l : model_->decoder_layers()) {
      const auto& ca = l->multihead_attn;
      w->add(ca->in_proj_weight.slice(0, 0, F));
      w->add(ca->in_proj_weight.slice(0, F, 3 * F));
      w->add(ca->out_proj->weight);
    }
    bf16_ = std::move(w);
  });
  return bf16_.get();
}

namespace {
// w (n, k) packed for packed_gemm; undefined where its rows are not whole panels.
Tensor packed_matrix(const Tensor& w) {
  if (w.size(0) % kPackedPanel != 0) return {};
  auto wc = w.contiguous();
  auto p = torch::empty({w.numel()}, w.options());
  pack_weights(wc.data_ptr<float>(), w.size(0), w.size(1), p.data_ptr<float>());
  io::release_mapped_pages(w.data_ptr(), w.nbytes());  // read again from the file if ever needed
  return p;
}
}  // namespace

const EngineWeights::StageOnePacks* EngineWeights::stage_one_packs() const {
  std::call_once(packs_once_, [this] {
    if (!fold_w.defined() || !packed_gemm_available()) return;
    const auto o = fold_w.options();
    if (!o.device().is_cpu() || o.dtype() != torch::kFloat) return;
    torch::NoGradGuard ng;
    auto& dec = model_->autoencoder->decoder;
    auto p = std::make_unique<StageOnePacks>();
    p->emb = packed_matrix(dec->embedding()->weight);
    for (auto& l : dec->transformer()->layer_parts())
      p->layers.push_back({packed_matrix(l.attn->to_qkv->weight), packed_matrix(l.attn->to_out->weight),
                           packed_matrix(l.mlp->l1->weight), packed_matrix(l.mlp->l2->weight)});
    packs_ = std::move(p);
    });
  return packs_.get();
}

bool uses_bf16_products(const EngineOptions& opts) {
  return opts.mode == Mode::Cached && opts.bf16_products && nn::bf16_products_available();
}

const torch::Tensor& EngineWeights::stream_pos_kernel() const {
  std::call_once(pos_once_, [this] {
    torch::NoGradGuard ng;
    pos_kernel_ = model_->audio_encoder->positional_kernel();
  });
  return pos_kernel_;
}

}  // namespace codetalker::infer
