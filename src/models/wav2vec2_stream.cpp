// Incremental wav2vec2 (design in wav2vec2_stream.h). The layer maths are the model's own
// (conv_block, positional, encoder_layer, its norms and projection, read in place); what is
// here is the bookkeeping of a stream: conv input tails, running GroupNorm statistics, the
// incremental interpolation, the rows kept for the positional conv and the key/value caches.
#include "codetalker/models/wav2vec2_stream.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "codetalker/io/error.h"

namespace codetalker {

using torch::Tensor;

struct Wav2Vec2Stream::Impl {
  Wav2Vec2Model model{nullptr};
  Options o;
  bool group = true;  // GroupNorm after conv 0 (base models); else LayerNorm per conv, per step
  std::vector<Tensor> conv_in;  // per conv layer: the input it has not consumed, (1, C, L)
  double a_sum = 0, a_sumsq = 0;
  int64_t a_n = 0;
  Tensor gn_s1, gn_s2;  // per-channel sums of the conv-0 outputs and their squares (double)
  int64_t gn_n = 0;
  Tensor conv50;  // 50 Hz conv features kept, rows [conv_base, conv_total)
  int64_t conv_base = 0, conv_total = 0;
  int64_t next_frame = 0;  // VOCASET: the next 30 fps row to interpolate
  Tensor proj;             // projected rows kept, [proj_base, proj_total)
  int64_t proj_base = 0, proj_total = 0;
  int64_t committed = 0;
  std::vector<Tensor> kc, vc;  // per layer: keys/values of the last committed rows, (1, m, H)

  Wav2Vec2ModelImpl& m() { return *model; }
  const Wav2Vec2Config& c() const { return model->config(); }

  double audio_var() const {
    if (o.fixed_stats) return o.fixed_stats->audio_var;
    const double n = static_cast<double>(std::max<int64_t>(1, a_n)), mean = a_sum / n;
    return std::max(0.0, a_sumsq / n - mean * mean);
  }

  // Conv 0's GroupNorm with running (or given) statistics, on the conv of the raw samples.
  Tensor group_norm0(const Tensor& z) {
    auto& gn = m().conv_layers_[0].group_norm;
    Tensor mean, var;
    if (o.fixed_stats) {
      mean = o.fixed_stats->mean;
      var = o.fixed_stats->var;
    } else {
      auto zd = z[0].to(torch::kDouble);  // (C, n)
      gn_s1 += zd.sum(1);
      gn_s2 += zd.pow(2).sum(1);
      gn_n += z.size(2);
      mean = gn_s1 / static_cast<double>(gn_n);
      var = (gn_s2 / static_cast<double>(gn_n) - mean * mean).clamp_min(0.0);
    }
    const double eps = gn->options.eps() * (audio_var() + 1e-5);  // eps·s² (header)
    auto scale = gn->weight.to(torch::kDouble) / (var + eps).sqrt();
    auto shift = gn->bias.to(torch::kDouble) - mean * scale;
    return z * scale.to(z.dtype()).view({1, -1, 1}) + shift.to(z.dtype()).view({1, -1, 1});
  }

  // New 50 Hz rows → projected rows.
  void add_conv_rows(const Tensor& rows) {  // (n, C)
    conv50 = conv50.defined() ? torch::cat({conv50, rows}, 0) : rows;
    conv_total += rows.size(0);
    Tensor x;
    if (o.mode == AudioMode::BIWI) {
      x = rows;
    } else {
      // 30 fps row i at 50 Hz position 5i/3: rows floor(5i/3) and the next, weights as
      // F.interpolate's (h0 = 1 − λ, h1 = λ).
      std::vector<int64_t> i0, i1;
      std::vector<float> h1;
      for (;; ++next_frame) {
        const int64_t a = 5 * next_frame / 3, frac = 5 * next_frame % 3;
        const int64_t b = frac ? a + 1 : a;
        if (b >= conv_total) break;
        i0.push_back(a - conv_base);
        i1.push_back(b - conv_base);
        h1.push_back(static_cast<float>(frac) / 3.0f);
      }
      if (i0.empty()) return;
      const auto n = static_cast<int64_t>(i0.size());
      auto l1 = torch::from_blob(h1.data(), {n, 1}).clone();
      x = (1.0f - l1) * conv50.index_select(0, torch::tensor(i0)) + l1 * conv50.index_select(0, torch::tensor(i1));
    }
    add_projected(x);
    if (committed > 0) trim_conv();
  }

  void add_projected(const Tensor& x) {  // (n, C) → (n, H)
    auto p = m().projection_->forward(m().proj_norm_->forward(x.unsqueeze(0))).squeeze(0);
    proj = proj.defined() && proj.size(0) > 0 ? torch::cat({proj, p}, 0) : p;
    proj_total += p.size(0);
  }

  // After the first commit only the rows the interpolation still needs are kept.
  void trim_conv() {
    const int64_t keep_from = o.mode == AudioMode::BIWI ? conv_total : std::min(conv_total, 5 * next_frame / 3);
    if (keep_from > conv_base) {
      conv50 = conv50.slice(0, keep_from - conv_base).clone();
      conv_base = keep_from;
    }
  }

  // Rows [committed, end): positional conv, transformer with the caches; commits `commit`.
  Tensor run(int64_t end, int64_t commit) {
    const int64_t c0 = committed, H = c().hidden_size, K = c().num_conv_pos_embeddings;
    const int64_t before = K / 2, after = K - 1 - K / 2;
    if (end <= c0) return torch::empty({0, H});
    if (end > proj_total || commit > end - c0 || std::max<int64_t>(0, c0 - before) < proj_base)
      throw Error("wav2vec2 stream: rows " + std::to_string(c0) + ".." + std::to_string(end) + " not available");
    const int64_t w0 = std::max<int64_t>(0, c0 - before);
    auto opts = proj.options();
    auto window = torch::cat({torch::zeros({w0 - (c0 - before), H}, opts), proj.slice(0, w0 - proj_base, end - proj_base),
                              torch::zeros({after, H}, opts)},
                             0)
                      .unsqueeze(0);
    auto x = proj.slice(0, c0 - proj_base, end - proj_base).unsqueeze(0);
    auto h = x + m().positional(window, o.pos_kernel, 0);
    const bool stable = c().do_stable_layer_norm;
    if (!stable) h = m().encoder_norm_->forward(h);
    for (size_t l = 0; l < m().layers_.size(); ++l) {
      Tensor k, v;
      h = m().encoder_layer(m().layers_[l], h, kc[l], vc[l], &k, &v);
      if (commit > 0 && o.context_rows > 0) {
        auto nk = torch::cat({kc[l], k.slice(1, 0, commit)}, 1), nv = torch::cat({vc[l], v.slice(1, 0, commit)}, 1);
        const int64_t drop = std::max<int64_t>(0, nk.size(1) - o.context_rows);
        kc[l] = drop ? nk.slice(1, drop).clone() : nk;
        vc[l] = drop ? nv.slice(1, drop).clone() : nv;
      }
    }
    if (stable) h = m().encoder_norm_->forward(h);
    committed += commit;
    if (commit > 0) {
      trim_conv();
      const int64_t keep_from = std::max<int64_t>(proj_base, committed - before);
      if (keep_from > proj_base) {
        proj = proj.slice(0, keep_from - proj_base).clone();
        proj_base = keep_from;
      }
    }
    return h[0].slice(0, 0, commit);
  }
};

Wav2Vec2Stream::Wav2Vec2Stream(Wav2Vec2Model model, Options o) : impl_(std::make_unique<Impl>()) {
  auto& s = *impl_;
  s.model = model;
  s.o = std::move(o);
  if (model->is_training()) throw Error("wav2vec2 stream: the model must be in eval mode");
  const auto& c = model->config();
  s.group = c.feat_extract_norm == "group";
  auto opts = model->proj_norm_->weight.options();
  if (opts.dtype() != torch::kFloat || !opts.device().is_cpu())
    throw Error("wav2vec2 stream: the model must be float32 on the CPU");
  if (!s.o.pos_kernel.defined()) {
    torch::NoGradGuard ng;
    s.o.pos_kernel = model->positional_kernel();
  }
  if (s.o.fixed_stats && (s.o.fixed_stats->mean.numel() != c.conv_dim[0] || s.o.fixed_stats->var.numel() != c.conv_dim[0]))
    throw Error("wav2vec2 stream: GroupNorm statistics need " + std::to_string(c.conv_dim[0]) + " channels");
  s.o.context_rows = std::max<int64_t>(0, s.o.context_rows);
  s.conv_in.resize(c.conv_dim.size());
  int64_t in = 1;
  for (size_t i = 0; i < c.conv_dim.size(); ++i) {
    s.conv_in[i] = torch::empty({1, in, 0}, opts);
    in = c.conv_dim[i];
  }
  s.gn_s1 = torch::zeros({c.conv_dim[0]}, torch::kDouble);
  s.gn_s2 = torch::zeros({c.conv_dim[0]}, torch::kDouble);
  s.kc.assign(static_cast<size_t>(c.num_hidden_layers), torch::empty({1, 0, c.hidden_size}, opts));
  s.vc = s.kc;
}

Wav2Vec2Stream::~Wav2Vec2Stream() = default;
Wav2Vec2Stream::Wav2Vec2Stream(Wav2Vec2Stream&&) noexcept = default;
Wav2Vec2Stream& Wav2Vec2Stream::operator=(Wav2Vec2Stream&&) noexcept = default;

void Wav2Vec2Stream::feed(const float* samples, int64_t n) {
  auto& s = *impl_;
  if (n <= 0) return;
  torch::NoGradGuard ng;
  for (int64_t i = 0; i < n; ++i) {
    const double x = samples[i];
    s.a_sum += x;
    s.a_sumsq += x * x;
  }
  s.a_n += n;
  auto x = torch::from_blob(const_cast<float*>(samples), {1, 1, n}).clone();
  if (!s.group) {  // LayerNorm models see the normalised samples (running statistics)
    const double mean = s.a_sum / static_cast<double>(s.a_n);
    x = (x - mean) / std::sqrt(s.audio_var() + 1e-5);
  }
  const auto& c = s.c();
  Tensor out;
  for (size_t i = 0; i < s.conv_in.size(); ++i) {
    auto buf = s.conv_in[i].size(2) ? torch::cat({s.conv_in[i], x}, 2) : x;
    const int64_t L = buf.size(2), k = c.conv_kernel[i], st = c.conv_stride[i];
    const int64_t n_out = L < k ? 0 : (L - k) / st + 1;
    s.conv_in[i] = buf.slice(2, std::min(L, n_out * st));
    if (n_out == 0) return;
    auto in = buf.slice(2, 0, (n_out - 1) * st + k);
    if (i == 0 && s.group) {
      auto& cl = s.m().conv_layers_[0];
      x = s.m().activation(s.group_norm0(cl.conv->forward(in)), c.feat_extract_activation);
    } else {
      x = s.m().conv_block(i, in);
    }
  }
  s.add_conv_rows(x[0].transpose(0, 1).contiguous());
}

int64_t Wav2Vec2Stream::samples_fed() const { return impl_->a_n; }
int64_t Wav2Vec2Stream::conv_rows() const { return impl_->conv_total; }
int64_t Wav2Vec2Stream::rows_available() const { return impl_->proj_total; }
int64_t Wav2Vec2Stream::rows_committed() const { return impl_->committed; }

torch::Tensor Wav2Vec2Stream::encode(int64_t commit) {
  torch::NoGradGuard ng;
  auto& s = *impl_;
  return s.run(s.proj_total, std::max<int64_t>(0, commit));
}

torch::Tensor Wav2Vec2Stream::finish(int64_t total_rows) {
  torch::NoGradGuard ng;
  auto& s = *impl_;
  if (s.committed == 0 && s.o.mode == AudioMode::Vocaset && s.conv_base == 0 && s.conv_total > 0 && total_rows > 0) {
    // The whole clip is here and nothing is out yet: the offline interpolation (clip length known).
    s.proj = Tensor();
    s.proj_total = s.proj_base = 0;
    s.add_projected(interpolate_50_to_30(s.conv50.unsqueeze(0), total_rows).squeeze(0));
  }
  const int64_t end = std::min(total_rows, s.proj_total);
  return s.run(end, std::max<int64_t>(0, end - s.committed));
}

torch::Tensor Wav2Vec2Stream::conv_features() const {
  const auto& s = *impl_;
  return s.conv50.defined() ? s.conv50 : torch::empty({0, s.c().conv_dim.back()});
}

}  // namespace codetalker
