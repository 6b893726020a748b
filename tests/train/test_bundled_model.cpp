// The bundled demo model (models/synth_stage{1,2}.pth.tar) against two baselines
// on held-out synthetic sentences of seen subjects (sentences 41-44, never used
// for training). Asserted: it moves the face closer to the truth than the static
// template does (lower LVE and MVE). Printed: the target gate (LVE 3x
// below the static template and below the sequence's own mean frame), which
// the current bundled model does not reach yet (models/README.md).
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "codetalker/codetalker.h"
#include "codetalker/data/synth.h"
#include "codetalker/eval/metrics.h"
#include "codetalker/eval/region.h"
#include "codetalker/io/audio.h"
#include "codetalker/io/pickle.h"
#include "test_support.h"

namespace fs = std::filesystem;
using namespace codetalker;

TEST(BundledModel, MovesCloserToTheTruthThanTheStaticTemplateOnHeldOutSentences) {
  const std::string root = test::source_dir();
  if (!fs::exists(root + "/models/synth_stage2.pth.tar")) GTEST_SKIP() << "bundled model absent";
  const std::string data = test::temp_dir("bundled-gate");
  data::synth::SynthOptions o;
  o.out = data;
  o.sentences = 1;  // only the held-out sentences matter here; the generator is deterministic per subject
  o.heldout = 4;
  o.quiet = true;
  data::synth::write_synth_dataset(o);

  Animator anim({root + "/config/synth/stage2.yaml", root + "/models/synth_stage2.pth.tar",
                 root + "/models/synth_stage1.pth.tar", root + "/config/synth/wav2vec2", {}});
  auto templates = io::pickle::load_array_dict(data + "/templates.pkl");
  const auto lips = eval::read_region(data + "/regions/lve.txt", false, anim.vertex_dim() / 3);
  const auto upper = eval::read_region(data + "/regions/fdd.txt", false, anim.vertex_dim() / 3);
  std::vector<eval::SequenceMetrics> model, still, mean;
  for (int s = 1; s <= 6; ++s)
    for (int n = 41; n <= 44; ++n) {
      char stem[64];
      std::snprintf(stem, sizeof stem, "SynthFace_%02d_sentence%02d", s, n);
      const std::string subject = data::subject_of(stem);
      eval::Motion gt = eval::load_motion(data + "/vertices_npy/" + stem + ".npy", 0, 2);  // 60 -> 30 fps
      auto tmpl = templates.at(subject).to_floats();
      Animation a = anim.animate_file(data + "/wav/" + stem + ".wav", tmpl, {subject, "", 1.0});
      eval::Motion pred{a.frames, a.vertex_dim / 3, a.vertices};
      if (pred.frames < gt.frames) gt.frames = pred.frames, gt.data.resize(gt.frames * gt.vertices * 3);
      eval::Motion flat{gt.frames, gt.vertices, {}}, avg{gt.frames, gt.vertices, {}};
      std::vector<float> m(gt.vertices * 3, 0.0f);
      for (int64_t t = 0; t < gt.frames; ++t)
        for (size_t k = 0; k < m.size(); ++k) m[k] += gt.frame(t)[k] / gt.frames;
      for (int64_t t = 0; t < gt.frames; ++t) {
        flat.data.insert(flat.data.end(), tmpl.begin(), tmpl.end());
        avg.data.insert(avg.data.end(), m.begin(), m.end());
      }
      model.push_back(eval::evaluate_sequence(gt, pred, tmpl, lips, upper));
      still.push_back(eval::evaluate_sequence(gt, flat, tmpl, lips, upper));
      mean.push_back(eval::evaluate_sequence(gt, avg, tmpl, lips, upper));
    }
  const auto am = eval::aggregate(model), as = eval::aggregate(still), amean = eval::aggregate(mean);
  std::printf("held-out LVE (24 sequences, %lld frames): model %.4e, static template %.4e, mean frame %.4e; "
              "FDD model %.4e; MVE model %.4e, static %.4e\n",
              static_cast<long long>(am.frames), am.lve, as.lve, amean.lve, am.fdd, am.mve, as.mve);
  std::printf("target gate (3x below static, below mean frame): %s\n",
              am.lve * 3 < as.lve && am.lve < amean.lve ? "met" : "NOT met");
  EXPECT_LT(am.lve, as.lve);
  EXPECT_LT(am.mve, as.mve);
}
