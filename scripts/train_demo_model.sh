#!/usr/bin/env bash
# Rebuilds the bundled demo model (models/synth_stage{1,2}.pth.tar) and the bundled face
# (models/synth_face.ply) from scratch: synthetic data, stage I (with the mesh-Laplacian term
# of config/synth/stage1.yaml), the speech encoder's pretraining, stage II, then the quality
# gate. About 25 minutes on 2 idle cores. See models/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."
CT=./build/codetalker
# (Re)generate the data when it is missing or was made for another face (vertex count).
if ! [ -f data/synth/stage1.yaml ] || [ "$(grep in_dim data/synth/stage1.yaml)" != "$(grep in_dim config/synth/stage1.yaml)" ]; then
  $CT -q synth-data --out data/synth
fi
# One BLAS thread: these models are small, and a second thread only adds synchronisation.
$CT -q --threads 1 train --config config/synth/stage1.yaml epochs 20 step_size 15
cp runs/synth/stage1/model/model.pth.tar models/synth_stage1.pth.tar
# The speech encoder learns speech -> mouth curves on fresh synthetic clips (words of sentences
# 1-40 only) before stage II, as the released pipeline starts from a pretrained wav2vec2. It
# does not depend on the face, so an existing runs/synth/wav2vec2 is kept.
[ -f runs/synth/wav2vec2/pytorch_model.bin ] || $CT --threads 1 pretrain-audio --arch config/synth/wav2vec2 \
  --out runs/synth/wav2vec2 --clips 1200 --epochs 12 --lr 1e-3 --seed 11
$CT -q --threads 1 train --config config/synth/stage2.yaml epochs 10 StepLR True step_size 6 gamma 0.3 \
  wav2vec2model_path runs/synth/wav2vec2
cp runs/synth/stage2/model/model.pth.tar models/synth_stage2.pth.tar
# The bundled face: the unseen test subject's (SynthFace_08), as written by synth-data.
cp data/synth/faces/SynthFace_08.ply models/synth_face.ply
./build/tests/test_models --gtest_filter='BundledModel.*'
