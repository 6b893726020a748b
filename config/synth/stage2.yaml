# Tiny CodeTalker config for the synthetic dataset (codetalker synth-data).
# Same architecture as config/vocaset/stage2.yaml, small sizes; epochs give about 1500 steps
# (240 train sequences x 6 epochs, batch 1).
DATA:
  dataset: vocaset
  data_root: data/synth
  wav_path: wav
  vertices_path: vertices_npy
  template_file: templates.pkl
  read_audio: True
  train_subjects: SynthFace_01 SynthFace_02 SynthFace_03 SynthFace_04 SynthFace_05 SynthFace_06
  val_subjects: SynthFace_07
  test_subjects: SynthFace_08

LOSS:
  loss: MSE
  motion_weight: 1.0
  reg_weight: 1.0

NETWORK:
  arch: stage2
  in_dim: 12108
  hidden_size: 64
  num_hidden_layers: 2
  num_attention_heads: 4
  intermediate_size: 128
  window_size: 1
  quant_factor: 0
  face_quan_num: 4
  neg: 0.2
  autoencoder: stage1_vocaset
  INaffine: False
  style_emb_method: nnemb

VQuantizer:
  n_embed: 64
  zquant_dim: 16

PREDICTOR:
  feature_dim: 64
  vertice_dim: 12108
  device: cpu
  period: 30
  vqvae_pretrained_path: models/synth_stage1.pth.tar
  wav2vec2model_path: config/synth/wav2vec2
  teacher_forcing: True
  num_layers: 2
  n_head: 4

TRAIN:
  use_sgd: False
  sync_bn: False
  train_gpu: [0]
  workers: 0
  batch_size: 1
  batch_size_val: 1
  base_lr: 0.0005
  StepLR: False
  warmup_steps: 1
  adaptive_lr: False
  factor: 0.3
  patience: 3
  threshold: 0.0001
  poly_lr: False
  epochs: 6
  step_size: 100
  gamma: 0.5
  start_epoch: 0
  power: 0.9
  momentum: 0.9
  weight_decay: 0.002
  manual_seed: 131
  print_freq: 10
  save_freq: 1
  save_path: runs/synth/stage2

  weight:
  resume:
  evaluate: True
  eval_freq: 2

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
