// From speech to the facecap rig (issue 30, "From speech"): the bundled demo clip (the CLI's
// `demo`), the bundled head fitted onto facecap's head and its motion moved there
// (retarget), then solved for facecap's 52 weights (rig::Rig): jawOpen follows the source's
// mouth aperture, every weight in [0, 1], and the residual as measured (docs/RIG.md: this
// synthetic motion lies outside the span of facecap's 52 shapes, so the residual is above
// the 15 % whatever the weights).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "codetalker/io/npy.h"
#include "codetalker/io/scene.h"
#include "codetalker/retarget.h"
#include "codetalker/rig.h"
#include "test_support.h"

namespace codetalker {
namespace {

const char* const kFacecap = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb";


TEST(RigChain, DemoClipOntoFacecap) {
  if (test::cli_path().empty()) GTEST_SKIP() << "the CLI is not built";
  const std::string facecap = test::shared_path(kFacecap);
  if (facecap.empty()) CT_SHARED_ABSENT << "shared file absent: " << kFacecap;
  const std::string dir = test::temp_dir("rig_chain");
  std::string output;
  ASSERT_EQ(test::run_command("'" + test::cli_path() + "' -q demo --no-video --out '" + dir + "/demo'", &output), 0) << output;
  const io::Array clip = io::read_npy(dir + "/demo/out.npy");
  const std::vector<float> frames = clip.to_floats();
  const int64_t T = clip.shape[0], width = static_cast<int64_t>(frames.size()) / T;

  const std::string root = test::source_dir();
  const io::Mesh source = io::read_mesh(root + "/models/synth_face.ply");
  ASSERT_EQ(width, 3 * source.num_vertices());
  const io::Scene scene = io::read_scene(facecap);
  const io::SceneMesh& head = scene.meshes[io::pick_scene_mesh(scene, "")];
  const retarget::Retarget rt(retarget::fit(source, "synth_face.ply", head.as_mesh(), facecap, head.name, {}));
  ASSERT_EQ(rt.target_vertices(), head.num_vertices());  // an open slit: nothing cut
  const std::vector<float> moved = rt.apply(frames.data(), T, width);

  const rig::Rig rig = rig::Rig::load(facecap);
  const rig::Solution s = rig.solve(moved.data(), T, 3 * rt.target_vertices());
  for (float w : s.weights) ASSERT_TRUE(w >= 0 && w <= 1) << w;
  // The source's aperture: its central lip pair (the default landmarks upper_lip / lower_lip).
  int64_t upper = -1, lower = -1;
  for (const auto& l : retarget::default_landmarks(root + "/models/landmarks", source.num_vertices())) {
    if (l.name == "upper_lip") upper = l.source_vertex;
    if (l.name == "lower_lip") lower = l.source_vertex;
  }
  ASSERT_GE(upper, 0);
  ASSERT_GE(lower, 0);
  size_t jaw = s.names.size();
  for (size_t k = 0; k < s.names.size(); ++k)
    if (s.names[k] == "jawOpen") jaw = k;
  ASSERT_LT(jaw, s.names.size());
  std::vector<double> aperture, jaw_open;
  for (int64_t t = 0; t < T; ++t) {
    const float* f = frames.data() + t * width;
    aperture.push_back(std::sqrt(std::pow(f[3 * upper] - f[3 * lower], 2) + std::pow(f[3 * upper + 1] - f[3 * lower + 1], 2) +
                                 std::pow(f[3 * upper + 2] - f[3 * lower + 2], 2)));
    jaw_open.push_back(s.frame(t)[jaw]);
  }
  EXPECT_GE(test::correlation(aperture, jaw_open), 0.85);
  // The jaw opens: facecap's lower teeth and tongue (pieces inside its head mesh) follow the
  // jaw, so jawOpen is not held back by them (its largest weight was 0.09 while they stayed).
  EXPECT_GE(*std::max_element(jaw_open.begin(), jaw_open.end()), 0.3);
  // Measured 36.5 % (67.8 % while the teeth stayed still); the issue asks for <= 15 %, which
  // this synthetic motion cannot reach on facecap: the unbounded least-squares fit of all 52
  // targets leaves 33.4 % (docs/RIG.md). A guard against worse.
  EXPECT_LE(s.report.residual_percent, 38) << "residual " << s.report.residual_percent << " %";
  std::printf("chain: %lld frames, residual %.1f %% of the motion, jawOpen/aperture correlation %.3f\n",
              static_cast<long long>(T), s.report.residual_percent, test::correlation(aperture, jaw_open));
}

}  // namespace
}  // namespace codetalker
