#!/usr/bin/env bash
# Rebuilds the bundled demo model (models/synth_stage{1,2}.pth.tar) from scratch:
# synthetic data, stage I, the speech encoder's pretraining, stage II, then the
# quality gate on held-out sentences. About 20 minutes on 2 cores. See models/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."
CT=./build/codetalker
[ -f data/synth/templates.pkl ] || $CT -q synth-data --out data/synth
# One BLAS thread: these models are small, and a second thread only adds synchronisation.
$CT -q --threads 1 train --config config/synth/stage1.yaml epochs 20 step_size 15
$CT -q --threads 1 train --config config/synth/stage1.yaml epochs 45 StepLR False base_lr 0.0005 \
  resume runs/synth/stage1/model/model.pth.tar
cp runs/synth/stage1/model/model.pth.tar models/synth_stage1.pth.tar
# The speech encoder learns speech -> mouth curves on fresh synthetic clips (words of sentences
# 1-40 only) before stage II, as the released pipeline starts from a pretrained wav2vec2.
$CT --threads 1 pretrain-audio --arch config/synth/wav2vec2 --out runs/synth/wav2vec2 \
  --clips 1200 --epochs 12 --lr 1e-3 --seed 11
$CT -q --threads 1 train --config config/synth/stage2.yaml epochs 10 StepLR True step_size 6 gamma 0.3 \
  wav2vec2model_path runs/synth/wav2vec2
cp runs/synth/stage2/model/model.pth.tar models/synth_stage2.pth.tar
./build/tests/test_models --gtest_filter='BundledModel.*'
