#include "command.h"

namespace codetalker::cli {

Command ablate_command();  // cmd_ablate.cpp (declared here, not in command.h, to keep the other commands' objects)
Command retarget_command();  // cmd_retarget.cpp (likewise)

const std::vector<Command>& commands() {
  static const std::vector<Command> all = {
      demo_command(),      // the bundled model on the bundled face
      prepare_command(),   // raw VOCASET/BIWI -> dataset layout
      synth_data_command(),  // synthetic dataset (eSpeak NG + generated face)
      pretrain_audio_command(),  // small wav2vec2 on synthetic speech (demo model)
      train_command(),     // stage I / stage II
      test_command(),
      predict_command(),   // speech -> animation
      stream_command(),    // live speech -> frames
      serve_command(),     // HTTP animation server + web viewer
      reconstruct_command(),
      eval_command(),      // LVE, FDD, MVE, reconstruction error
      lipdist_command(),
      codebook_command(),  // code usage / collapse check
      ablate_command(),    // the supplement's tables (InstanceNorm, CE decoder, codebook sweep)
      render_command(),    // animation -> MP4 with audio
      export_command(),    // animation -> glTF 2.0 (.glb) with morph targets
      retarget_command(),  // any head mesh: fit the template onto it, transfer animations
      study_command(),     // user study: A/B videos, web server, report
      audio_features_command(),
      bench_command(),     // inference engine timings
      rig_command(),       // blendshape rig: ARKit weights from a vertex animation
      selfcheck_command(),
  };
  return all;
}

}  // namespace codetalker::cli
