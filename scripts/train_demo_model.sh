#!/usr/bin/env bash
# Rebuilds the bundled demo model (models/synth_stage{1,2}.pth.tar) and the bundled face
# (models/synth_face.ply): synthetic data, stage I (config/synth/stage1.yaml: zero-initialised
# output layer, mesh-Laplacian term, learning rate decayed to 2.6e-5), stage II, then the
# quality gate. See models/README.md.
#
# Stage II trains with scheduled sampling (`scheduled_sampling 0.5`, not in the released recipe:
# half of the previous-frame inputs are the model's own free-running frames), which removes the
# exposure bias that left the teacher-forced model's lips damped at inference (models/README.md).
#
# KEEP_STAGE1=1 keeps the bundled stage I (models/synth_stage1.pth.tar) instead of retraining it
# (13 minutes): the current stage II was trained against it.
#
# The speech encoder: stage II starts by default from the current bundled stage II
# (`weight models/synth_stage2.pth.tar`: its trained speech encoder and predictor; the file is
# only replaced once the new one is trained). FROM_SCRATCH=1 instead pretrains the speech encoder
# first (pretrain-audio, about 20 more minutes on 2 cores; kept in runs/synth/wav2vec2) and
# starts stage II from it, as the model was first made.
set -euo pipefail
cd "$(dirname "$0")/.."
CT=./build/codetalker
# The data is deterministic; regenerated every time so that it is this checkout's head and rig.
$CT -q synth-data --out data/synth
# One BLAS thread: these models are small, and a second thread only adds synchronisation.
if [ -z "${KEEP_STAGE1:-}" ]; then
  $CT -q --threads 1 train --config config/synth/stage1.yaml
  cp runs/synth/stage1/model/model.pth.tar models/synth_stage1.pth.tar
fi
if [ -n "${FROM_SCRATCH:-}" ]; then
  # The speech encoder learns speech -> mouth curves on fresh synthetic clips (words of
  # sentences 1-40 only) before stage II, as the released pipeline starts from a pretrained
  # wav2vec2. It does not depend on the face, so an existing runs/synth/wav2vec2 is kept.
  [ -f runs/synth/wav2vec2/pytorch_model.bin ] || $CT --threads 1 pretrain-audio --arch config/synth/wav2vec2 \
    --out runs/synth/wav2vec2 --clips 1200 --epochs 12 --lr 1e-3 --seed 11
  # A fresh predictor: the longer schedule the first model was made with (not rerun since
  # scheduled sampling was added; models/README.md).
  START=(wav2vec2model_path runs/synth/wav2vec2 epochs 10 step_size 6)
else
  # Fine-tunes the current bundled stage II: 4 epochs (960 steps), lr 5e-4 then 1.5e-4.
  START=(weight models/synth_stage2.pth.tar epochs 4 step_size 2)
fi
$CT -q --threads 1 train --config config/synth/stage2.yaml StepLR True gamma 0.3 scheduled_sampling 0.5 "${START[@]}"
cp runs/synth/stage2/model/model.pth.tar models/synth_stage2.pth.tar
# The bundled face: the unseen test subject's (SynthFace_08), as written by synth-data.
cp data/synth/faces/SynthFace_08.ply models/synth_face.ply
./build/tests/test_models --gtest_filter='BundledModel.*'
