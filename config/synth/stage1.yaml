# Tiny CodeTalker config for the synthetic dataset (codetalker synth-data).
# Same architecture as config/vocaset/stage1.yaml, small sizes; epochs give about 2400 steps
# (240 train sequences x 10 epochs, batch 1).
# The learning rate falls x0.4 every 2 epochs: with the zero-initialised output layer
# (TRAIN below), the final learning rate sets how much frame-to-frame noise the decoder leaves
# on the skin (models/README.md).
DATA:
  dataset: vocaset
  data_root: data/synth
  wav_path: wav
  vertices_path: vertices_npy
  template_file: templates.pkl
  read_audio: False
  train_subjects: SynthFace_01 SynthFace_02 SynthFace_03 SynthFace_04 SynthFace_05 SynthFace_06
  val_subjects: SynthFace_07
  test_subjects: SynthFace_08

LOSS:
  quant_loss_weight: 1.0
  # Not in the released recipe (default 0): keeps the decoded displacement smooth over the skin
  # (models/README.md).
  laplacian_weight: 4
  laplacian_mesh: data/synth/synth_face.ply

NETWORK:
  arch: stage1_vocaset
  in_dim: 12108
  hidden_size: 64
  num_hidden_layers: 2
  num_attention_heads: 4
  intermediate_size: 128
  window_size: 1
  quant_factor: 0
  face_quan_num: 4
  neg: 0.2
  INaffine: False

VQuantizer:
  n_embed: 64
  zquant_dim: 16

TRAIN:
  use_sgd: False
  sync_bn: False
  train_gpu: [0]
  workers: 0
  batch_size: 1
  batch_size_val: 1
  base_lr: 0.001
  StepLR: True
  warmup_steps: 1
  adaptive_lr: False
  factor: 0.3
  patience: 3
  threshold: 0.0001
  poly_lr: False
  epochs: 10
  step_size: 2
  gamma: 0.4
  start_epoch: 0
  power: 0.9
  momentum: 0.9
  weight_decay: 0.002
  # Not in the released recipe (default False): the decoder's output layer starts at zero
  # (models/README.md).
  zero_init_output: True
  manual_seed: 131
  print_freq: 10
  save_freq: 1
  save_path: runs/synth/stage1

  weight:
  resume:
  evaluate: True
  eval_freq: 3

Distributed:
  dist_url: tcp://127.0.0.1:6701
  dist_backend: 'nccl'
  multiprocessing_distributed: True
  world_size: 1
  rank: 0

TEST:
  test_workers: 0
  test_gpu: [0]
  test_batch_size: 1
  save: True
  model_path:
  save_folder:
