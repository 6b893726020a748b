// The engine's autoregressive loop state (DecoderState, engine.h): per-layer key/value caches
// (all rows for exact, a window for cached), the cross-attention folded onto blocks of audio
// memory, the stage-I conv as stacked taps with InstanceNorm as running sums, and the
// single-row products (BLAS gemv, the packed or half-precision kernels).
#include "codetalker/infer/engine.h"

#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <tuple>
#include <vector>

#include "codetalker/io/error.h"
#include "engine_internal.h"
#include "gemv.h"

namespace codetalker::infer {

using torch::Tensor;

namespace {

// Rows appended to a preallocated buffer that doubles when full.
struct RowBuffer {
  Tensor buf;  // (cap, cols)
  int64_t n = 0;
  void init(int64_t cols, int64_t cap, const torch::TensorOptions& o) {
    buf = torch::empty({std::max<int64_t>(cap, 16), cols}, o);
    n = 0;
  }
  void reserve(int64_t rows) {
    if (rows <= buf.size(0)) return;
    auto nb = torch::empty({std::max(rows, 2 * buf.size(0)), buf.size(1)}, buf.options());
    nb.narrow(0, 0, n).copy_(buf.narrow(0, 0, n));
    buf = nb;
  }
  void append(const Tensor& rows) {
    const int64_t k = rows.size(0);
    reserve(n + k);
    buf.narrow(0, n, k).copy_(rows);
    n += k;
  }
  Tensor rows(int64_t from, int64_t to) const { return buf.narrow(0, from, to - from); }
  Tensor all() const { return buf.narrow(0, 0, n); }
};

// Per-head keys/values of the last `w` rows, laid out (heads, cap, hd) so a head's keys are
// contiguous. The buffer doubles up to 2w rows; once full, the newest w−1 rows move to the
// front (one copy per w appends), so memory stays bounded for any clip length.
struct WindowCache {
  Tensor k, v;
  int64_t n = 0, w = 1;
  void init(int64_t heads, int64_t hd, int64_t window, const torch::TensorOptions& o) {
    w = window;
    k = torch::empty({heads, std::min<int64_t>(2 * w, 256), hd}, o);
    v = torch::empty_like(k);
    n = 0;
  }
  void append(const Tensor& krow, const Tensor& vrow) {  // (heads, 1, hd)
    if (n == k.size(1)) {
      if (k.size(1) < 2 * w) {
        auto grow = [&](Tensor& t) {
          auto nt = torch::empty({t.size(0), std::min(2 * t.size(1), 2 * w), t.size(2)}, t.options());
          nt.narrow(1, 0, n).copy_(t.narrow(1, 0, n));
          t = nt;
        };
        grow(k);
        grow(v);
      } else {
        const int64_t keep = w - 1;
        k.narrow(1, 0, keep).copy_(k.narrow(1, n - keep, keep));
        v.narrow(1, 0, keep).copy_(v.narrow(1, n - keep, keep));
        n = keep;
      }
    }
    k.narrow(1, n, 1).copy_(krow);
    v.narrow(1, n, 1).copy_(vrow);
    ++n;
  }
  int64_t size() const { return std::min(n, w); }
  Tensor keys() const { return k.narrow(1, n - size(), size()); }
  Tensor values() const { return v.narrow(1, n - size(), size()); }
};

struct LN {
  Tensor w, b;
  double eps = 1e-5;
  explicit LN(const torch::nn::LayerNorm& m = nullptr) {
    if (m) {
      w = m->weight;
      b = m->bias;
      eps = m->options.eps();
    }
  }
  Tensor operator()(const Tensor& x) const { return torch::layer_norm(x, {x.size(-1)}, w, b, eps); }
};

// Window and cached modes: the cross-modal decoder's self-attention sees at most this many
// frames, the longest sequence the released decoder handles (its biased mask is built for 600),
// so time and memory per frame stay bounded on long clips.
constexpr int64_t kCrossContext = 600;

using LoopMatrix = EngineWeights::LoopMatrix;

struct CrossLayer {
  Tensor w_qkv, b_qkv, w_o, b_o;         // self-attention
  LoopMatrix h_qkv, h_o, h1, h2;         // cached mode: half-precision or int8 copies (else undefined)
  Tensor w_cq, b_cq, w_ckv, b_ckv, w_co, b_co;  // cross-attention
  Tensor w1, b1, w2, b2;
  LN n1, n2, n3;
  WindowCache self;  // exact: every earlier row; window/cached: the last kCrossContext
  // Cross-attention folded onto a block of memory rows [blk0, blk0 + blk_n), per (row, head):
  // score = x·U + c (U = W_q,hᵀ k_h / √hd) and the head's output-projected value P = W_o,h v_h.
  Tensor U, c, P;  // (rows·heads, F), (rows·heads), (rows·heads, F)
  int64_t blk0 = 0, blk_n = 0;
};

struct S1Layer {
  LN n_attn, n_mlp;
  Tensor w_qkv, w_o, b_o, w1, b1, w2, b2;
  LoopMatrix h_qkv, h_o, h1, h2;  // cached mode: half-precision or int8 copies (else undefined)
  Tensor p_qkv, p_o, p1, p2;      // exact and window modes: packed copies (packed_gemm; else undefined)
  int64_t heads = 1;
  double scale = 1;
  WindowCache cache;  // cached mode: keys/values of the last W frames
};

}  // namespace

struct DecoderState::Impl {
  CodeTalker model{nullptr};
  EngineOptions opts;
  std::shared_ptr<const EngineWeights> weights;
  CodeTalkerConfig c;
  int64_t F = 0, heads = 0, hd = 0, H = 0, C = 0, D = 0;
  torch::TensorOptions o;
  Tensor style;        // (1, F)
  Tensor slopes;       // (heads, 1, 1)
  Tensor ppe;          // (period, F)
  std::vector<CrossLayer> cross;
  Tensor feat_w;       // (H*C, F)
  Tensor next_input;   // (1, F) input of the next step, PPE not yet added
  double flops = 0;
  int64_t done = 0;

  // stage I
  Tensor pre_w, pre_b;       // BIWI linear_embedding_pre
  Tensor conv_w, conv_b;     // (5·D, D): the k5 conv's taps stacked, (D)
  double neg = 0.2;
  bool inorm = true;
  Tensor in_w, in_b;         // affine InstanceNorm (optional)
  Tensor emb_w, emb_b, pe0;  // linear_embedding, positional row 0
  Tensor emb_p;              // exact and window modes: linear_embedding packed
  std::vector<S1Layer> s1;
  Tensor fold_w, fold_b;     // vertice_map ∘ vertice_map_reverse
  LoopMatrix feat_h, conv_h, emb_h, fold_h;  // cached mode: half-precision or int8 copies
  Tensor out_w, out_b;       // vertice_map_reverse
  LoopMatrix out_h;          // cached mode: its copy for the frames of step(true), made on first use
  RowBuffer memory;          // audio memory rows (S, F)
  RowBuffer taps, A;         // per stage-I input row its 5 tap products (5·D); activations after conv+LeakyReLU
  RowBuffer feats, zq;       // (T*H, C)
  std::vector<Tensor> idx;
  // Cached mode, float32 on the CPU: every per-frame product through infer/gemv.h (no BLAS call
  // in the loop), the quantizer's search over codebook (N, C) with its squared norms included.
  bool own_kernels = false;
  Tensor codebook, code_sq;
  torch::Tensor sum1, sum2;  // double running sums of the final activation rows
  int64_t final_rows = 0;

  void count_flops(const Tensor& x, const Tensor& w) {
    flops += 2.0 * static_cast<double>(x.numel() / x.size(-1)) * static_cast<double>(w.size(0) * w.size(1));
  }

  // x·wᵀ (+ b), rows x (m, K), through one of infer/gemv.h's kernels:
  // kernel(x's rows, their stride, the bias or null, y (m, n) contiguous).
  template <class Kernel>
  Tensor own_product(const Tensor& x, const Tensor& w, const Tensor& b, Kernel kernel) {
    count_flops(x, w);
    auto xc = x.stride(1) == 1 ? x : x.contiguous();
    auto bc = b.defined() ? b.contiguous() : Tensor();
    auto y = torch::empty({x.size(0), w.size(0)}, x.options());
    kernel(xc.data_ptr<float>(), xc.stride(0), bc.defined() ? bc.data_ptr<float>() : nullptr, y.data_ptr<float>());
    return y;
  }

  // x·wᵀ (+ b); wh: w in half precision or int8 (cached mode on CPU), used for a single row.
  Tensor lin(const Tensor& x, const Tensor& w, const Tensor& b = {}, const LoopMatrix& wh = {}) {
    // One row through infer/gemv.h: the half/int8 copy when there is one, else (cached mode on
    // the CPU) the float32 weights themselves.
    if (x.size(0) == 1 && (wh.defined() || (own_kernels && w.is_contiguous())))
      return own_product(x, w, b, [&](const float* xr, int64_t, const float* bias, float* y) {
        if (wh.scale.defined())
          int8_gemv(wh.data.data_ptr<int8_t>(), wh.scale.data_ptr<float>(), xr, bias, y, w.size(0), w.size(1));
        else if (wh.defined())
          half_gemv(reinterpret_cast<const uint16_t*>(wh.data.data_ptr<at::Half>()), xr, bias, y, w.size(0), w.size(1));
        else
          float_gemv(w.data_ptr<float>(), xr, bias, y, w.size(0), w.size(1));
      });
    count_flops(x, w);
    if (x.size(0) == 1) {  // one row: a matrix-vector product (BLAS gemv streams w ~2.5x faster than gemm)
      auto v = x.reshape({-1});
      return (b.defined() ? torch::addmv(b, w, v) : torch::mv(w, v)).unsqueeze(0);
    }
    return b.defined() ? torch::addmm(b, x, w.t()) : torch::mm(x, w.t());
  }

  // x·wᵀ (+ b) for rows x (m, K) through packed_gemm where w has a packed copy (`packed`, its
  // columns from col0 on: w is those columns of the packed matrix), else lin(). One row too:
  // the originals are never read again once packed (their pages stay given back).
  Tensor plin(const Tensor& x, const Tensor& w, const Tensor& b, const Tensor& packed, int64_t col0 = 0) {
    if (!packed.defined()) return lin(x, w, b);
    return own_product(x, w, b, [&](const float* xr, int64_t lda, const float* bias, float* y) {
      packed_gemm(xr, lda, packed.data_ptr<float>() + col0 * w.size(1), w.size(0), w.size(1), bias, y, w.size(0),
                  x.size(0));
    });
  }

  void init(CodeTalker m, const Style& s, const EngineOptions& eo) {
    torch::NoGradGuard ng;
    model = m;
    opts = eo;
    c = m->config();
    if (!engine_supports(c))
      throw Error("inference engine: stage-I quant_factor " + std::to_string(c.vq.quant_factor) +
                  " is not supported (only 0, as in the released configs); use --mode reference");
    if ((eo.mode == Mode::Window || eo.mode == Mode::Cached) && eo.window < 1)
      throw Error("inference engine: the window must be at least 1 frame");
    F = c.feature_dim;
    heads = c.n_head;
    hd = F / heads;
    H = c.vq.face_quan_num;
    C = c.vq.zquant_dim;
    D = c.vq.hidden_size;
    auto w0 = m->feat_map->weight;
    o = w0.options();
    style = m->style_embedding(s).reshape({1, F}).detach();
    // Slopes exactly as biased_causal_mask computes them (bias = slope·(−floor((i−j)/p))).
    auto bias2 = biased_causal_mask(heads, 2 * c.period + 1, c.period);  // row 2p+... holds −2·slope
    slopes = (bias2.select(1, c.period).select(1, 0) / -1.0).reshape({heads, 1, 1}).to(o);
    ppe = m->ppe.reshape({-1, F}).slice(0, 0, c.period).to(o);
    for (auto& l : m->decoder_layers()) {
      CrossLayer x;
      auto sa = l->self_attn, ca = l->multihead_attn;
      x.w_qkv = sa->in_proj_weight;
      x.b_qkv = sa->in_proj_bias;
      x.w_o = sa->out_proj->weight;
      x.b_o = sa->out_proj->bias;
      x.w_cq = ca->in_proj_weight.slice(0, 0, F);
      x.b_cq = ca->in_proj_bias.slice(0, 0, F);
      x.w_ckv = ca->in_proj_weight.slice(0, F, 3 * F);
      x.b_ckv = ca->in_proj_bias.slice(0, F, 3 * F);
      x.w_co = ca->out_proj->weight;
      x.b_co = ca->out_proj->bias;
      x.w1 = l->linear1->weight;
      x.b1 = l->linear1->bias;
      x.w2 = l->linear2->weight;
      x.b2 = l->linear2->bias;
      x.n1 = LN(l->norm1);
      x.n2 = LN(l->norm2);
      x.n3 = LN(l->norm3);
      x.self.init(heads, hd, eo.mode == Mode::Exact ? std::numeric_limits<int64_t>::max() / 4 : kCrossContext, o);
      cross.push_back(std::move(x));
    }
    feat_w = m->feat_map->weight;

    auto& dec = m->autoencoder->decoder;
    if (dec->embedding_pre()) {
      pre_w = dec->embedding_pre()->weight;
      pre_b = dec->embedding_pre()->bias;
    }
    auto block = dec->expander_blocks().at(0);
    auto conv = expander_conv(m);
    conv_w = conv_taps(conv, D);
    conv_b = conv->bias;
    neg = c.vq.neg;
    inorm = c.vq.instance_norm;
    if (inorm && c.vq.in_affine) {
      auto in = block->ptr(2)->as<torch::nn::InstanceNorm1d>();
      in_w = in->weight;
      in_b = in->bias;
    }
    emb_w = dec->embedding()->weight;
    emb_b = dec->embedding()->bias;
    pe0 = dec->pos_embedding()->pe.select(0, 0).reshape({1, D}).to(o);
    for (auto& p : dec->transformer()->layer_parts()) {
      S1Layer l;
      l.n_attn = LN(p.attn_norm);
      l.n_mlp = LN(p.mlp_norm);
      l.w_qkv = p.attn->to_qkv->weight;
      l.w_o = p.attn->to_out->weight;
      l.b_o = p.attn->to_out->bias;
      l.heads = p.attn->heads;
      l.scale = p.attn->scale;
      l.w1 = p.mlp->l1->weight;
      l.b1 = p.mlp->l1->bias;
      l.w2 = p.mlp->l2->weight;
      l.b2 = p.mlp->l2->bias;
      if (eo.mode == Mode::Cached) l.cache.init(l.heads, D / l.heads, eo.window, o);
      s1.push_back(l);
    }
    out_w = dec->output()->weight;
    out_b = dec->output()->bias;
    const bool want_halves = eo.mode == Mode::Cached && eo.half_weights;
    weights = eo.weights ? eo.weights : EngineWeights::prepare(m, eo.mode == Mode::Cached, eo);
    if (weights->model_id != m->feat_map->weight.data_ptr() || !weights->fold_w.defined())
      throw Error("inference engine: the prepared weights belong to another model (prepare them again)");
    fold_w = weights->fold_w;
    fold_b = weights->fold_b;
    if (const EngineWeights::LoopCopies* hw = want_halves ? weights->loop_copies(eo.int8_weights) : nullptr) {
      for (size_t i = 0; i < cross.size(); ++i) {
        const auto& h = hw->cross.at(i);
        std::tie(cross[i].h_qkv, cross[i].h_o, cross[i].h1, cross[i].h2) = std::tie(h.qkv, h.o, h.w1, h.w2);
      }
      for (size_t i = 0; i < s1.size(); ++i) {
        const auto& h = hw->s1.at(i);
        std::tie(s1[i].h_qkv, s1[i].h_o, s1[i].h1, s1[i].h2) = std::tie(h.qkv, h.o, h.w1, h.w2);
      }
      feat_h = hw->feat;
      conv_h = hw->conv;
      emb_h = hw->emb;
      fold_h = hw->fold;
    }
    if (eo.mode != Mode::Cached && eo.packed_products)
      if (const EngineWeights::StageOnePacks* pk = weights->stage_one_packs()) {
        emb_p = pk->emb;
        for (size_t i = 0; i < s1.size(); ++i)
          std::tie(s1[i].p_qkv, s1[i].p_o, s1[i].p1, s1[i].p2) =
              std::tie(pk->layers.at(i).qkv, pk->layers.at(i).o, pk->layers.at(i).w1, pk->layers.at(i).w2);
      }
    own_kernels = opts.mode == Mode::Cached && o.device().is_cpu() && o.dtype() == torch::kFloat;
    if (own_kernels) {
      codebook = model->autoencoder->quantize->embedding->weight.detach().contiguous();
      code_sq = codebook.pow(2).sum(1).contiguous();
    }
    memory.init(F, 256, o);
    taps.init(5 * D, 256, o);
    A.init(D, 256, o);
    feats.init(C, 256 * H, o);
    zq.init(C, 256 * H, o);
    sum1 = torch::zeros({D}, o.dtype(torch::kDouble));
    sum2 = torch::zeros({D}, o.dtype(torch::kDouble));
    next_input = style;  // the first input has no vertice_map bias
  }

  int64_t memory_rows() const { return memory.n; }

  int64_t frames_ready() const {
    const int64_t s = memory_rows();
    return s / dataset_traits(c).audio_rows_per_frame;
  }

  void add_memory(Tensor rows) {
    torch::NoGradGuard ng;
    memory.append(rows.reshape({-1, F}).to(o));
  }

  // Memory keys/values of rows [a0, a0 + rows) folded into each layer's U, c, P (see CrossLayer):
  // one batched product per block instead of two F×F weight reads per step and layer.
  void fold_memory_block(int64_t a0) {
    const int64_t rows = std::min<int64_t>(64, memory.n - a0);
    auto mem = memory.rows(a0, a0 + rows);
    const double rs = 1.0 / std::sqrt(static_cast<double>(hd));
    const nn::Bf16Weights* b16 = nn::Bf16Scope::current();
    for (auto& l : cross) {
      const Tensor* q16 = b16 ? b16->find(l.w_cq) : nullptr;
      const Tensor* o16 = b16 ? b16->find(l.w_co) : nullptr;
      auto kv = q16 && o16 ? nn::linear(mem, l.w_ckv, l.b_ckv) : lin(mem, l.w_ckv, l.b_ckv);
      auto k = kv.slice(1, 0, F).reshape({rows, heads, hd}).transpose(0, 1);  // (h, rows, hd)
      auto v = kv.slice(1, F, 2 * F).reshape({rows, heads, hd}).transpose(0, 1);
      auto cc = torch::matmul(k, l.b_cq.reshape({heads, hd, 1})).squeeze(2) * rs;  // (h, rows)
      if (q16 && o16) {  // bfloat16 products (cached mode with bf16_products)
        auto u = torch::matmul(k.to(torch::kBFloat16), q16->reshape({heads, hd, F})).to(torch::kFloat) * rs;
        l.U = u.transpose(0, 1).reshape({rows * heads, F}).contiguous();
        // P for every (row, head) as one product with W_o: row (r, h) holds v_h[r] in head h's
        // columns and zeros elsewhere (W_o's bfloat16 copy is then used as it is stored).
        auto vb = torch::zeros({rows, heads, heads, hd}, o);
        for (int64_t h = 0; h < heads; ++h) vb.select(1, h).select(1, h).copy_(v.select(0, h));
        l.P = nn::linear(vb.view({rows * heads, F}), l.w_co, {});
      } else {
        auto u = torch::matmul(k, l.w_cq.reshape({heads, hd, F})) * rs;                  // (h, rows, F)
        auto pv = torch::matmul(v, l.w_co.reshape({F, heads, hd}).permute({1, 2, 0}));  // (h, rows, F)
        l.U = u.transpose(0, 1).reshape({rows * heads, F}).contiguous();
        l.P = pv.transpose(0, 1).reshape({rows * heads, F}).contiguous();
      }
      l.c = cc.t().reshape({rows * heads}).contiguous();
      l.blk0 = a0;
      l.blk_n = rows;
      flops += 8.0 * static_cast<double>(rows * F * F);
    }
  }

  // Softmax attention of q (heads, 1, hd) over k, v (heads, n, hd), q already scaled.
  // On CPU in float32 one kernel per layer (no BLAS call: a batched 1-row product went through
  // OpenBLAS's packing gemm, and its pool's spinning competed with the loop's second thread).
  static Tensor attend(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& bias) {
    const int64_t heads = q.size(0), n = k.size(1), hd = q.size(2);
    if (q.device().is_cpu() && q.scalar_type() == torch::kFloat && q.size(1) == 1 && k.stride(2) == 1 &&
        k.stride(1) == hd && k.strides() == v.strides() && (!bias.defined() || bias.numel() == heads * n)) {
      auto qc = q.contiguous();
      auto bc = bias.defined() ? bias.contiguous() : Tensor();
      auto out = torch::empty({heads, 1, hd}, q.options());
      attend_one_row(qc.data_ptr<float>(), k.data_ptr<float>(), v.data_ptr<float>(), k.stride(0),
                     bc.defined() ? bc.data_ptr<float>() : nullptr, out.data_ptr<float>(), heads, n, hd);
      return out;
    }
    auto att = torch::matmul(q, k.transpose(1, 2));
    if (bias.defined()) att = att + bias;
    return torch::matmul(torch::softmax(att, -1), v);  // (heads, 1, hd)
  }

  // Cross-attention of x (1, F) over the folded memory rows [r0, r0 + nr) of layer l (`rows`
  // audio rows × heads), output projection and its bias included.
  Tensor cross_attend(const CrossLayer& l, const Tensor& x, int64_t r0, int64_t nr, int64_t rows) {
    auto U = l.U.narrow(0, r0, nr), P = l.P.narrow(0, r0, nr), cb = l.c.narrow(0, r0, nr);
    if (!x.device().is_cpu() || x.scalar_type() != torch::kFloat) {
      auto score = torch::addmm(cb.view({1, nr}), x, U.t());
      auto a = torch::softmax(score.view({rows, heads}), 0).view({1, nr});
      return torch::addmm(l.b_co, a, P);
    }
    Tensor a = torch::ones({nr}, x.options());  // one audio row per frame (VOCASET): weight 1 per head
    if (rows > 1) {
      auto xc = x.contiguous();
      auto score = torch::empty({rows, heads}, x.options());
      float_gemv(U.data_ptr<float>(), xc.data_ptr<float>(), cb.data_ptr<float>(), score.data_ptr<float>(), nr, F);
      a = torch::softmax(score, 0).reshape({nr}).contiguous();
    }
    auto out = torch::empty({1, F}, x.options());
    weighted_row_sum(P.data_ptr<float>(), a.data_ptr<float>(), nr, F, out.data_ptr<float>());
    return out.add_(l.b_co);
  }

  // The cross-modal decoder for frame i: input row (1, F) with PPE → feat (1, H*C).
  Tensor cross_step(Tensor x, int64_t i) {
    const int64_t n = std::min(i + 1, cross.empty() ? 1 : cross[0].self.w);  // rows attended to
    // −floor((i−j)/p) for j = i+1−n..i, times each head's slope (the released float32 table).
    auto dist = torch::arange(i + 1 - n, i + 1, torch::TensorOptions().dtype(torch::kLong).device(o.device()));
    auto alibi = (-torch::div(i - dist, c.period, "floor")).to(o.dtype());
    auto bias = slopes * alibi.view({1, 1, n});
    const int64_t r = dataset_traits(c).audio_rows_per_frame, a0 = r * i, a1 = r * i + r;
    const double rs = std::sqrt(static_cast<double>(hd));
    for (auto& l : cross) {
      auto qkv = lin(x, l.w_qkv, l.b_qkv, l.h_qkv);  // (1, 3F)
      auto q = qkv.slice(1, 0, F).view({heads, 1, hd});
      l.self.append(qkv.slice(1, F, 2 * F).view({heads, 1, hd}), qkv.slice(1, 2 * F, 3 * F).view({heads, 1, hd}));
      auto sa = attend(q / rs, l.self.keys(), l.self.values(), bias);
      flops += 4.0 * static_cast<double>(n * F);
      x = l.n1(x + lin(sa.reshape({1, F}), l.w_o, l.b_o, l.h_o));
      if (a0 < l.blk0 || a1 > l.blk0 + l.blk_n) fold_memory_block(a0);
      const int64_t r0 = (a0 - l.blk0) * heads, nr = (a1 - a0) * heads;
      x = l.n2(x + cross_attend(l, x, r0, nr, a1 - a0));
      flops += 4.0 * static_cast<double>(nr * F);
      x = l.n3(x + lin(torch::relu(lin(x, l.w1, l.b1, l.h1)), l.w2, l.b2, l.h2));
    }
    return lin(x, feat_w, {}, feat_h);
  }

  // Conv (k5, replicate padding over the first `n` input rows) + LeakyReLU for rows [from, n):
  // row j sums tap k of input row clamp(j + k − 2), each input's tap products computed once.
  Tensor conv_rows(int64_t from, int64_t n) {
    auto lo = torch::TensorOptions().dtype(torch::kLong).device(o.device());
    auto j = torch::arange(from, n, lo).unsqueeze(1);
    auto k = torch::arange(0, 5, lo).unsqueeze(0);
    auto src = ((j + k - 2).clamp(0, n - 1) * 5 + k).reshape({-1});
    auto x = taps.all().view({-1, D}).index_select(0, src).view({n - from, 5, D}).sum(1) + conv_b;
    return torch::leaky_relu(x, neg);
  }

  // One stage-I layer over rows x (m, D); last_only: only the last row is returned.
  Tensor s1_layer(const S1Layer& l, const Tensor& x, bool last_only) {
    const int64_t m = x.size(0), hdim = D / l.heads;
    auto y = l.n_attn(x);
    Tensor q, k, v;
    if (last_only) {
      q = plin(y.narrow(0, m - 1, 1), l.w_qkv.slice(0, 0, D), {}, l.p_qkv);
      auto kv = plin(y, l.w_qkv.slice(0, D, 3 * D), {}, l.p_qkv, D);
      k = kv.slice(1, 0, D);
      v = kv.slice(1, D, 2 * D);
    } else {
      auto qkv = plin(y, l.w_qkv, {}, l.p_qkv);
      q = qkv.slice(1, 0, D);
      k = qkv.slice(1, D, 2 * D);
      v = qkv.slice(1, 2 * D, 3 * D);
    }
    const int64_t mq = q.size(0);
    Tensor out;
    if (l.p_qkv.defined() && hdim % kPackedPanel == 0) {  // with the packed products: no BLAS call
      out = torch::empty({mq, D}, x.options());
      attend_rows(q.data_ptr<float>(), q.stride(0), k.data_ptr<float>(), k.stride(0), v.data_ptr<float>(), v.stride(0),
                  out.data_ptr<float>(), D, l.heads, mq, m, hdim, static_cast<float>(l.scale));
    } else {
      auto qh = q.reshape({mq, l.heads, hdim}).transpose(0, 1);  // (h, mq, hd)
      auto kh = k.reshape({m, l.heads, hdim}).transpose(0, 1);
      auto vh = v.reshape({m, l.heads, hdim}).transpose(0, 1);
      auto att = torch::softmax(torch::matmul(qh, kh.transpose(1, 2)) * l.scale, -1);
      out = torch::matmul(att, vh).transpose(0, 1).reshape({mq, D});
    }
    flops += 4.0 * static_cast<double>(mq * m * D);
    auto xr = last_only ? x.narrow(0, m - 1, 1) : x;
    auto h = xr + plin(out, l.w_o, l.b_o, l.p_o);
    return h + plin(torch::gelu(plin(l.n_mlp(h), l.w1, l.b1, l.p1), "tanh"), l.w2, l.b2, l.p2);
  }

  // Cached mode: one new row x (1, D) through a stage-I layer, attending to the keys/values
  // cached when each of the last W frames was new.
  Tensor s1_layer_cached(S1Layer& l, const Tensor& x) {
    const int64_t hdim = D / l.heads;
    auto qkv = lin(l.n_attn(x), l.w_qkv, {}, l.h_qkv);
    auto q = qkv.slice(1, 0, D).view({l.heads, 1, hdim});
    l.cache.append(qkv.slice(1, D, 2 * D).view({l.heads, 1, hdim}), qkv.slice(1, 2 * D, 3 * D).view({l.heads, 1, hdim}));
    auto out = attend(q * l.scale, l.cache.keys(), l.cache.values(), {}).reshape({1, D});
    flops += 4.0 * static_cast<double>(l.cache.keys().size(1) * D);
    auto h = x + lin(out, l.w_o, l.b_o, l.h_o);
    return h + lin(torch::gelu(lin(l.n_mlp(h), l.w1, l.b1, l.h1), "tanh"), l.w2, l.b2, l.h2);
  }

  // Cached mode on CPU: the quantizer's nearest entries through the row kernel (its two tiny
  // products, 16×64 by 64×256, were large enough for OpenBLAS to wake its pool every frame,
  // whose spinning then took the core the loop's second thread needs). argmin of |e|² − 2·z·e
  // (|z|² is the same for every entry), first index on ties; the values are the
  // straight-through z + (e − z), elementwise as the quantizer computes them.
  std::pair<Tensor, Tensor> nearest_codes(const Tensor& f) {
    auto fc = f.contiguous();
    const int64_t N = codebook.size(0);
    auto indices = torch::empty({H, 1}, torch::kLong);
    std::vector<float> dots(static_cast<size_t>(N));
    const float* sq = code_sq.data_ptr<float>();
    for (int64_t h = 0; h < H; ++h) {
      float_gemv(codebook.data_ptr<float>(), fc.data_ptr<float>() + h * C, nullptr, dots.data(), N, C);
      int64_t best = 0;
      float best_d = sq[0] - 2 * dots[0];
      for (int64_t j = 1; j < N; ++j) {
        const float d = sq[j] - 2 * dots[j];
        if (d < best_d) best_d = d, best = j;
      }
      indices.data_ptr<int64_t>()[h] = best;
    }
    auto e = codebook.index_select(0, indices.view({H}));
    return {indices, fc + (e - fc)};
  }

  // InstanceNorm of activation rows with the running statistics of n rows.
  Tensor normalise(const Tensor& a, const Tensor& mean, const Tensor& rstd) {
    if (!inorm) return a;
    auto h = (a - mean) * rstd;
    if (in_w.defined()) h = h * in_w + in_b;
    return h;
  }

  // The InstanceNorm statistics (mean, 1/std) of the first n activation rows: the final rows'
  // running sums plus the rows that may still change (undefined without InstanceNorm).
  std::pair<Tensor, Tensor> instance_stats(int64_t n) const {
    if (!inorm) return {};
    auto s1v = sum1.clone(), s2v = sum2.clone();
    if (final_rows < n) {
      auto prov = A.rows(final_rows, n).to(torch::kDouble);
      s1v += prov.sum(0);
      s2v += (prov * prov).sum(0);
    }
    auto mu = s1v / static_cast<double>(n);
    auto var = (s2v / static_cast<double>(n) - mu * mu).clamp_min(0);
    return {mu.to(o.dtype()), torch::rsqrt(var + 1e-5).to(o.dtype())};
  }

  // Activation rows a (m, D) through linear_embedding and the stage-I transformer; last_only:
  // the last row's output (1, D), its last layer run for that row alone.
  Tensor stage_one(const Tensor& a, const Tensor& mean, const Tensor& rstd, bool last_only) {
    auto x = plin(normalise(a, mean, rstd), emb_w, emb_b, emb_p) + pe0;
    for (size_t l = 0; l < s1.size(); ++l) x = s1_layer(s1[l], x, last_only && l + 1 == s1.size());
    return x;
  }

  // Every frame so far through the stage-I decoder with the clip's statistics (T, V*3).
  Tensor decode_all() {
    torch::NoGradGuard ng;
    const auto [mean, rstd] = instance_stats(done);
    return lin(stage_one(A.rows(0, done), mean, rstd, /*last_only=*/false), out_w, out_b);
  }

  torch::Tensor step(bool want_frame) {
    torch::NoGradGuard ng;
    const int64_t i = done;
    if (i >= frames_ready()) throw Error("inference engine: step " + std::to_string(i) + " has no audio memory yet");
    auto feat = cross_step(next_input + ppe.narrow(0, i % c.period, 1), i);  // (1, H*C)
    auto f = feat.view({1, H, C});
    Tensor z;  // straight-through values z + (e − z), (H, C)
    if (own_kernels) {
      auto [indices, values] = nearest_codes(f.view({H, C}));
      z = values;
      idx.push_back(indices);
    } else {
      auto q = model->autoencoder->quantize->forward(f);
      z = q.z_q.permute({0, 2, 1}).reshape({H, C});
      idx.push_back(q.indices);
    }
    feats.append(f.view({H, C}));
    zq.append(z);
    // Stage I: append this frame's code vector, refresh the last 3 conv rows.
    auto p = z.reshape({1, H * C});
    if (pre_w.defined()) p = lin(p, pre_w, pre_b);
    taps.append(lin(p, conv_w, {}, conv_h));
    const int64_t n = i + 1;
    const int64_t from = std::max<int64_t>(0, n - 3);
    auto fresh = conv_rows(from, n);  // rows from..n-1; row n-3 is now final
    A.reserve(n);
    A.buf.narrow(0, from, n - from).copy_(fresh);
    A.n = n;
    while (final_rows < n - 2) {  // rows ≤ n−3 never change again
      auto r = A.buf.select(0, final_rows).to(torch::kDouble);
      sum1 += r;
      sum2 += r * r;
      ++final_rows;
    }
    const auto [mean, rstd] = instance_stats(n);
    Tensor x;
    if (opts.mode == Mode::Cached) {  // the newest frame only, once
      x = lin(normalise(A.rows(n - 1, n), mean, rstd), emb_w, emb_b, emb_h) + pe0;
      for (auto& l : s1) x = s1_layer_cached(l, x);
    } else {
      const int64_t s0 = opts.mode == Mode::Window ? std::max<int64_t>(0, n - opts.window) : 0;
      x = stage_one(A.rows(s0, n), mean, rstd, /*last_only=*/true);
    }
    // x: (1, D), the last row after the stage-I transformer.
    next_input = lin(x, fold_w, fold_b, fold_h) + style;
    ++done;
    if (!want_frame) return {};
    if (!out_h.defined() && opts.mode == Mode::Cached && opts.half_weights)
      if (const LoopMatrix* m = weights->frame_copy(opts.int8_weights)) out_h = *m;
    return lin(x, out_w, out_b.defined() ? out_b : Tensor(), out_h).reshape({-1});
  }
};

DecoderState::DecoderState(CodeTalker model, const Style& style, const EngineOptions& opts)
    : impl_(std::make_unique<Impl>()) {
  if (opts.mode == Mode::Reference) throw Error("inference engine: the reference mode has no decoder state");
  impl_->init(model, style, opts);
}
DecoderState::~DecoderState() = default;
DecoderState::DecoderState(DecoderState&&) noexcept = default;
DecoderState& DecoderState::operator=(DecoderState&&) noexcept = default;

void DecoderState::add_memory(const torch::Tensor& rows) { impl_->add_memory(rows); }
int64_t DecoderState::memory_rows() const { return impl_->memory_rows(); }
int64_t DecoderState::frames_ready() const { return impl_->frames_ready(); }
int64_t DecoderState::frames_done() const { return impl_->done; }
torch::Tensor DecoderState::step(bool want_frame) { return impl_->step(want_frame); }
torch::Tensor DecoderState::decode_all() { return impl_->decode_all(); }
torch::Tensor DecoderState::codes() const { return impl_->zq.all().t().unsqueeze(0).contiguous(); }
torch::Tensor DecoderState::feat() const { return impl_->feats.all().unsqueeze(0); }
torch::Tensor DecoderState::indices() const { return torch::cat(impl_->idx, 0); }
double DecoderState::flops() const { return impl_->flops; }

}  // namespace codetalker::infer
