#include "codetalker/infer/engine.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <mutex>
#include <tuple>

#include "codetalker/io/error.h"

namespace codetalker::infer {

using torch::Tensor;

Mode parse_mode(const std::string& name) {
  if (name == "exact") return Mode::Exact;
  if (name == "window") return Mode::Window;
  if (name == "reference") return Mode::Reference;
  throw Error("unknown engine mode '" + name + "' (exact, window or reference)");
}

const char* mode_name(Mode m) {
  switch (m) {
    case Mode::Exact: return "exact";
    case Mode::Window: return "window";
    case Mode::Reference: return "reference";
  }
  return "?";
}

bool engine_supports(const CodeTalkerConfig& c) { return c.vq.quant_factor == 0; }

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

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

// Per-head key/value cache laid out (heads, cap, hd) so a head's keys are contiguous.
struct HeadCache {
  Tensor k, v;
  int64_t n = 0;
  void init(int64_t heads, int64_t hd, int64_t cap, const torch::TensorOptions& o) {
    k = torch::empty({heads, std::max<int64_t>(cap, 16), hd}, o);
    v = torch::empty_like(k);
    n = 0;
  }
  void append(const Tensor& krow, const Tensor& vrow) {  // (heads, 1, hd)
    if (n == k.size(1)) {
      auto grow = [&](Tensor& t) {
        auto nt = torch::empty({t.size(0), 2 * t.size(1), t.size(2)}, t.options());
        nt.narrow(1, 0, n).copy_(t.narrow(1, 0, n));
        t = nt;
      };
      grow(k);
      grow(v);
    }
    k.narrow(1, n, 1).copy_(krow);
    v.narrow(1, n, 1).copy_(vrow);
    ++n;
  }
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

struct CrossLayer {
  Tensor w_qkv, b_qkv, w_o, b_o;         // self-attention
  Tensor w_cq, b_cq, w_ckv, b_ckv, w_co, b_co;  // cross-attention
  Tensor w1, b1, w2, b2;
  LN n1, n2, n3;
  HeadCache self;
  RowBuffer mem_k, mem_v;  // (S, F) memory keys / values
};

struct S1Layer {
  LN n_attn, n_mlp;
  Tensor w_qkv, w_o, b_o, w1, b1, w2, b2;
  int64_t heads = 1;
  double scale = 1;
};

// vertice_map(vertice_map_reverse(h)) = (Wm·Wr)·h + (Wm·br + bm), folded in double precision
// over blocks of V*3 (bounded memory), cached per weight tensors (and their versions).
std::pair<Tensor, Tensor> folded_feedback(CodeTalker& m) {
  struct Entry {
    const void *wm, *wr;
    uint32_t vm, vr;
    Tensor print;  // sampled weights: an address reused by another model does not match
    Tensor w, b;
  };
  static std::mutex mu;
  static std::vector<Entry> cache;
  torch::NoGradGuard ng;
  const Tensor& wm = m->vertice_map->weight;
  auto out = m->autoencoder->decoder->output();
  const Tensor& wr = out->weight;
  auto sample = [](const Tensor& t) {
    auto f = t.reshape({-1});
    return f.slice(0, 0, f.numel(), std::max<int64_t>(1, f.numel() / 97));
  };
  auto print = torch::cat({sample(wm), sample(wr)});
  std::lock_guard<std::mutex> lock(mu);
  for (auto& e : cache)
    if (e.wm == wm.data_ptr() && e.wr == wr.data_ptr() && e.vm == wm._version() && e.vr == wr._version() &&
        e.print.sizes() == print.sizes() && torch::equal(e.print, print))
      return {e.w, e.b};
  const int64_t V3 = wm.size(1), blk = 8192;
  auto acc = torch::zeros({wm.size(0), wr.size(1)}, wm.options().dtype(torch::kDouble));
  auto b = m->vertice_map->bias.to(torch::kDouble);
  for (int64_t s = 0; s < V3; s += blk) {
    const int64_t e = std::min(V3, s + blk);
    auto wms = wm.slice(1, s, e).to(torch::kDouble);
    acc.addmm_(wms, wr.slice(0, s, e).to(torch::kDouble));
    if (out->bias.defined()) b += torch::mv(wms, out->bias.slice(0, s, e).to(torch::kDouble));
  }
  if (cache.size() >= 4) cache.erase(cache.begin());
  cache.push_back({wm.data_ptr(), wr.data_ptr(), static_cast<uint32_t>(wm._version()), static_cast<uint32_t>(wr._version()),
                   print.clone(), acc.to(wm.dtype()), b.to(wm.dtype())});
  return {cache.back().w, cache.back().b};
}

}  // namespace

void prepare_engine(CodeTalker& model) {
  if (engine_supports(model->config())) folded_feedback(model);
}

struct DecoderState::Impl {
  CodeTalker model{nullptr};
  EngineOptions opts;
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
  Tensor conv_w, conv_b;     // (D, 5D), (D)
  double neg = 0.2;
  bool inorm = true;
  Tensor in_w, in_b;         // affine InstanceNorm (optional)
  Tensor emb_w, emb_b, pe0;  // linear_embedding, positional row 0
  std::vector<S1Layer> s1;
  Tensor fold_w, fold_b;     // vertice_map ∘ vertice_map_reverse
  Tensor out_w, out_b;       // vertice_map_reverse
  RowBuffer P, A;            // stage-I input rows (after pre), activations after conv+LeakyReLU
  RowBuffer feats, zq;       // (T*H, C)
  std::vector<Tensor> idx;
  torch::Tensor sum1, sum2;  // double running sums of the final activation rows
  int64_t final_rows = 0;

  Tensor lin(const Tensor& x, const Tensor& w, const Tensor& b = {}) {
    flops += 2.0 * static_cast<double>(x.numel() / x.size(-1)) * static_cast<double>(w.size(0) * w.size(1));
    return b.defined() ? torch::addmm(b, x, w.t()) : torch::mm(x, w.t());
  }

  void init(CodeTalker m, const Style& s, const EngineOptions& eo) {
    torch::NoGradGuard ng;
    model = m;
    opts = eo;
    c = m->config();
    if (!engine_supports(c))
      throw Error("inference engine: stage-I quant_factor " + std::to_string(c.vq.quant_factor) +
                  " is not supported (only 0, as in the released configs); use --mode reference");
    if (eo.mode == Mode::Window && eo.window < 1) throw Error("inference engine: the window must be at least 1 frame");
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
      x.self.init(heads, hd, 256, o);
      x.mem_k.init(F, 256, o);
      x.mem_v.init(F, 256, o);
      cross.push_back(std::move(x));
    }
    feat_w = m->feat_map->weight;

    auto& dec = m->autoencoder->decoder;
    if (dec->embedding_pre()) {
      pre_w = dec->embedding_pre()->weight;
      pre_b = dec->embedding_pre()->bias;
    }
    auto block = dec->expander_blocks().at(0);
    auto conv = block->ptr(0)->as<torch::nn::Conv1d>();
    if (!conv) throw Error("inference engine: unexpected stage-I expander layout");
    conv_w = conv->weight.permute({0, 2, 1}).reshape({D, -1}).contiguous();  // (D, 5·D), tap-major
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
      s1.push_back(l);
    }
    out_w = dec->output()->weight;
    out_b = dec->output()->bias;
    std::tie(fold_w, fold_b) = folded_feedback(m);
    P.init(D, 256, o);
    A.init(D, 256, o);
    feats.init(C, 256 * H, o);
    zq.init(C, 256 * H, o);
    sum1 = torch::zeros({D}, o.dtype(torch::kDouble));
    sum2 = torch::zeros({D}, o.dtype(torch::kDouble));
    next_input = style;  // the first input has no vertice_map bias
  }

  int64_t memory_rows() const { return cross.empty() ? 0 : cross[0].mem_k.n; }

  int64_t frames_ready() const {
    const int64_t s = memory_rows();
    return c.dataset == Variant::BIWI ? s / 2 : s;
  }

  void add_memory(Tensor rows) {
    torch::NoGradGuard ng;
    rows = rows.reshape({-1, F}).to(o);
    for (auto& l : cross) {
      auto kv = lin(rows, l.w_ckv, l.b_ckv);
      l.mem_k.append(kv.slice(1, 0, F));
      l.mem_v.append(kv.slice(1, F, 2 * F));
    }
  }

  // Softmax attention of q (heads, 1, hd) over k, v (heads, n, hd), q already scaled.
  static Tensor attend(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& bias) {
    auto att = torch::matmul(q, k.transpose(1, 2));
    if (bias.defined()) att = att + bias;
    return torch::matmul(torch::softmax(att, -1), v);  // (heads, 1, hd)
  }

  // The cross-modal decoder for frame i: input row (1, F) with PPE → feat (1, H*C).
  Tensor cross_step(Tensor x, int64_t i) {
    const int64_t n = i + 1;
    // −floor((i−j)/p) for j = 0..i, times each head's slope (the released float32 table).
    auto dist = torch::arange(n, torch::TensorOptions().dtype(torch::kLong).device(o.device()));
    auto alibi = (-torch::div(i - dist, c.period, "floor")).to(o.dtype());
    auto bias = slopes * alibi.view({1, 1, n});
    const int64_t a0 = c.dataset == Variant::BIWI ? 2 * i : i, a1 = c.dataset == Variant::BIWI ? 2 * i + 2 : i + 1;
    const double rs = std::sqrt(static_cast<double>(hd));
    for (auto& l : cross) {
      auto qkv = lin(x, l.w_qkv, l.b_qkv);  // (1, 3F)
      auto q = qkv.slice(1, 0, F).view({heads, 1, hd});
      l.self.append(qkv.slice(1, F, 2 * F).view({heads, 1, hd}), qkv.slice(1, 2 * F, 3 * F).view({heads, 1, hd}));
      auto sa = attend(q / rs, l.self.k.narrow(1, 0, n), l.self.v.narrow(1, 0, n), bias);
      flops += 4.0 * static_cast<double>(n * F);
      x = l.n1(x + lin(sa.reshape({1, F}), l.w_o, l.b_o));
      auto cq = lin(x, l.w_cq, l.b_cq).view({heads, 1, hd});
      auto mk = l.mem_k.rows(a0, a1).view({a1 - a0, heads, hd}).transpose(0, 1);
      auto mv = l.mem_v.rows(a0, a1).view({a1 - a0, heads, hd}).transpose(0, 1);
      auto ca = attend(cq / rs, mk, mv, {});
      x = l.n2(x + lin(ca.reshape({1, F}), l.w_co, l.b_co));
      x = l.n3(x + lin(torch::relu(lin(x, l.w1, l.b1)), l.w2, l.b2));
    }
    return lin(x, feat_w);
  }

  // Conv (k5, replicate padding over the first `n` rows of P) + LeakyReLU for rows [from, n).
  Tensor conv_rows(int64_t from, int64_t n) {
    auto j = torch::arange(from, n, torch::TensorOptions().dtype(torch::kLong).device(o.device())).unsqueeze(1);
    auto taps = torch::arange(-2, 3, torch::TensorOptions().dtype(torch::kLong).device(o.device())).unsqueeze(0);
    auto src = (j + taps).clamp(0, n - 1).reshape({-1});
    auto x = P.all().index_select(0, src).reshape({n - from, -1});  // (m, 5·D) tap-major
    return torch::leaky_relu(lin(x, conv_w, conv_b), neg);
  }

  // One stage-I layer over rows x (m, D); last_only: only the last row is returned.
  Tensor s1_layer(const S1Layer& l, const Tensor& x, bool last_only) {
    const int64_t m = x.size(0), hdim = D / l.heads;
    auto y = l.n_attn(x);
    Tensor q, k, v;
    if (last_only) {
      q = lin(y.narrow(0, m - 1, 1), l.w_qkv.slice(0, 0, D));
      auto kv = lin(y, l.w_qkv.slice(0, D, 3 * D));
      k = kv.slice(1, 0, D);
      v = kv.slice(1, D, 2 * D);
    } else {
      auto qkv = lin(y, l.w_qkv);
      q = qkv.slice(1, 0, D);
      k = qkv.slice(1, D, 2 * D);
      v = qkv.slice(1, 2 * D, 3 * D);
    }
    const int64_t mq = q.size(0);
    auto qh = q.reshape({mq, l.heads, hdim}).transpose(0, 1);  // (h, mq, hd)
    auto kh = k.reshape({m, l.heads, hdim}).transpose(0, 1);
    auto vh = v.reshape({m, l.heads, hdim}).transpose(0, 1);
    auto att = torch::softmax(torch::matmul(qh, kh.transpose(1, 2)) * l.scale, -1);
    auto out = torch::matmul(att, vh).transpose(0, 1).reshape({mq, D});
    flops += 4.0 * static_cast<double>(mq * m * D);
    auto xr = last_only ? x.narrow(0, m - 1, 1) : x;
    auto h = xr + lin(out, l.w_o, l.b_o);
    return h + lin(torch::gelu(lin(l.n_mlp(h), l.w1, l.b1), "tanh"), l.w2, l.b2);
  }

  // InstanceNorm of activation rows with the running statistics of n rows.
  Tensor normalise(const Tensor& a, const Tensor& mean, const Tensor& rstd) {
    if (!inorm) return a;
    auto h = (a - mean) * rstd;
    if (in_w.defined()) h = h * in_w + in_b;
    return h;
  }

  torch::Tensor step(bool want_frame) {
    torch::NoGradGuard ng;
    const int64_t i = done;
    if (i >= frames_ready()) throw Error("inference engine: step " + std::to_string(i) + " has no audio memory yet");
    auto feat = cross_step(next_input + ppe.narrow(0, i % c.period, 1), i);  // (1, H*C)
    auto f = feat.view({1, H, C});
    auto q = model->autoencoder->quantize->forward(f);
    auto z = q.z_q.permute({0, 2, 1}).reshape({H, C});  // straight-through values
    feats.append(f.view({H, C}));
    zq.append(z);
    idx.push_back(q.indices);
    // Stage I: append this frame's code vector, refresh the last 3 conv rows.
    auto p = z.reshape({1, H * C});
    if (pre_w.defined()) p = lin(p, pre_w, pre_b);
    P.append(p);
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
    Tensor mean, rstd;
    if (inorm) {
      auto s1v = sum1.clone(), s2v = sum2.clone();
      if (final_rows < n) {
        auto prov = A.rows(final_rows, n).to(torch::kDouble);
        s1v += prov.sum(0);
        s2v += (prov * prov).sum(0);
      }
      auto mu = s1v / static_cast<double>(n);
      auto var = (s2v / static_cast<double>(n) - mu * mu).clamp_min(0);
      mean = mu.to(o.dtype());
      rstd = torch::rsqrt(var + 1e-5).to(o.dtype());
    }
    const int64_t s0 = opts.mode == Mode::Window ? std::max<int64_t>(0, n - opts.window) : 0;
    auto x = lin(normalise(A.rows(s0, n), mean, rstd), emb_w, emb_b) + pe0;
    for (size_t l = 0; l < s1.size(); ++l) x = s1_layer(s1[l], x, l + 1 == s1.size());
    // x: (1, D), the last row after the stage-I transformer.
    next_input = lin(x, fold_w, fold_b) + style;
    ++done;
    if (!want_frame) return {};
    return lin(x, out_w, out_b.defined() ? out_b : Tensor()).reshape({-1});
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
torch::Tensor DecoderState::codes() const { return impl_->zq.all().t().unsqueeze(0).contiguous(); }
torch::Tensor DecoderState::feat() const { return impl_->feats.all().unsqueeze(0); }
torch::Tensor DecoderState::indices() const { return torch::cat(impl_->idx, 0); }
double DecoderState::flops() const { return impl_->flops; }

// ---------------------------------------------------------------- final decode

torch::Tensor decode_codes(CodeTalker& model, const torch::Tensor& codes, const EngineOptions& opts) {
  torch::NoGradGuard ng;
  auto& ae = model->autoencoder;
  const auto& vq = ae->config();
  const int64_t HC = vq.face_quan_num * vq.zquant_dim;
  const int64_t T = codes.size(2) / vq.face_quan_num;
  const int64_t L = 2 * std::max<int64_t>(opts.window, 1);
  if (opts.mode != Mode::Window || T <= L || !engine_supports(model->config()))
    return ae->decode(codes).squeeze(0);
  auto& dec = ae->decoder;
  // Holders copied: the accessors are const, forward() is not.
  auto pre = dec->embedding_pre();
  auto block = dec->expander_blocks().at(0);
  auto emb = dec->embedding();
  auto pos = dec->pos_embedding();
  auto transformer = dec->transformer();
  auto output = dec->output();
  // Per-frame code vectors → expander conv + LeakyReLU + InstanceNorm over the whole clip
  // (linear in T), then the transformer and output projection per window.
  auto z = codes.permute({0, 2, 1}).reshape({1, T, HC});
  if (pre) z = pre->forward(z);
  auto h = block->forward(z.permute({0, 2, 1}).contiguous());  // (1, D, T)
  h = emb->forward(h.permute({0, 2, 1}));                       // (1, T, D)
  h = pos->forward(h);
  const int64_t hop = L / 2;
  auto out = torch::zeros({T, vq.in_dim}, codes.options());
  auto wsum = torch::zeros({T, 1}, codes.options());
  for (int64_t s = 0;; s += hop) {
    const int64_t e = std::min(T, s + L), s0 = e - s < L ? std::max<int64_t>(0, e - L) : s;
    auto y = output->forward(transformer->forward(h.slice(1, s0, e))).squeeze(0);  // (e−s0, V*3)
    auto t = torch::arange(s0, e, codes.options()).unsqueeze(1);
    auto w = torch::minimum(t - s0 + 1, static_cast<double>(e) - t);  // tent
    out.slice(0, s0, e).add_(y * w);
    wsum.slice(0, s0, e).add_(w);
    if (e == T) break;
  }
  return out / wsum;
}

// ---------------------------------------------------------------- predict

torch::Tensor predict(CodeTalker& model, const torch::Tensor& audio, const torch::Tensor& tmpl, const Style& style,
                      const EngineOptions& opts, PredictTrace* trace,
                      const std::function<void(int64_t, int64_t)>& on_frame, EngineStats* stats) {
  torch::NoGradGuard ng;
  EngineStats st;
  const double t0 = now_s();
  if (opts.mode == Mode::Reference || !engine_supports(model->config())) {
    // The released algorithm; its encoder time is measured separately for the benchmark table.
    auto out = model->predict(audio, tmpl, style, trace, on_frame);
    st.loop_s = now_s() - t0;
    st.frames = out.size(0);
    if (stats) *stats = st;
    return out;
  }
  const auto& c = model->config();
  auto t = tmpl.reshape({1, -1});
  if (t.size(1) != c.vertice_dim)
    throw Error("template has " + std::to_string(t.size(1) / 3) + " vertices, the model expects " +
                std::to_string(c.vertice_dim / 3));
  int64_t frames = 0;
  auto memory = model->audio_memory(audio, 0, &frames);
  if (frames <= 0) throw Error("audio too short for one animation frame");
  if (trace) trace->audio_features = memory;
  const double t1 = now_s();
  st.wav2vec2_s = t1 - t0;
  DecoderState ds(model, style, opts);
  ds.add_memory(memory);
  std::vector<Tensor> fed;
  for (int64_t i = 0; i < frames; ++i) {
    auto v = ds.step(trace != nullptr);
    if (trace) fed.push_back(v.unsqueeze(0));
    if (on_frame) on_frame(i + 1, frames);
  }
  const double t2 = now_s();
  st.loop_s = t2 - t1;
  st.loop_flops = ds.flops();
  auto codes = ds.codes();
  auto out = decode_codes(model, codes, opts) + t;
  st.decode_s = now_s() - t2;
  st.frames = frames;
  if (trace) {
    trace->feat_out = ds.feat();
    trace->indices = ds.indices();
    trace->step_frames = torch::cat(fed, 0);
  }
  if (stats) *stats = st;
  return out;
}

}  // namespace codetalker::infer
