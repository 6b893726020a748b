#include <gtest/gtest.h>
#include <torch/torch.h>

#include "codetalker/models/state_dict.h"
#include "codetalker/models/vq_autoencoder.h"

using namespace codetalker;

static VQConfig tiny(Variant v) {
  VQConfig c;
  c.variant = v;
  c.in_dim = 300;
  c.hidden_size = 64;
  c.num_hidden_layers = 2;
  c.num_attention_heads = 4;
  c.intermediate_size = 96;
  c.face_quan_num = 4;
  c.n_embed = 32;
  c.zquant_dim = v == Variant::Vocaset ? 16 : 8;
  return c;
}

TEST(VQAutoEncoder, StateDictNamesFollowTheReleasedLayout) {
  VQAutoEncoder m(tiny(Variant::Vocaset));
  auto sd = module_state(*m);
  ASSERT_EQ(sd.size(), 59u);
  EXPECT_EQ(sd[0].first, "encoder.vertice_mapping.0.weight");
  EXPECT_EQ(sd[2].first, "encoder.squasher.0.0.weight");
  EXPECT_EQ(sd[6].first, "encoder.encoder_transformer.net.0.fn.fn.to_qkv.weight");
  EXPECT_EQ(sd.back().first, "quantize.embedding.weight");
  VQAutoEncoder b(tiny(Variant::BIWI));
  bool has_post = false, has_bias = false;
  for (auto& kv : module_state(*b)) {
    has_post |= kv.first == "encoder.encoder_linear_embedding_post.net.weight";
    has_bias |= kv.first == "decoder.vertice_map_reverse.bias";
  }
  EXPECT_TRUE(has_post);
  EXPECT_FALSE(has_bias);
}

TEST(VQAutoEncoder, QuantFactorChangesTheCodeRateAndRestoresLength) {
  for (int qf : {0, 1, 2}) {
    auto c = tiny(Variant::Vocaset);
    c.quant_factor = qf;
    VQAutoEncoder m(c);
    m->eval();
    auto x = torch::randn({1, 16, 300});
    auto out = m->forward(x, torch::zeros({1, 300}));
    EXPECT_EQ(out.recon.sizes(), x.sizes()) << "qf " << qf;
    EXPECT_EQ(out.quant.indices.size(0), (16 >> qf) * c.face_quan_num) << "qf " << qf;
  }
}
