# Demo config for the bundled synthetic model (codetalker predict / demo).
DATA:
  dataset: vocaset
  data_root: data/synth
  wav_path: wav
  vertices_path: vertices_npy
  template_file: templates.pkl
  train_subjects: SynthFace_01 SynthFace_02 SynthFace_03 SynthFace_04 SynthFace_05 SynthFace_06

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

DEMO:
  model_path: models/synth_stage2.pth.tar
  condition: SynthFace_01
  subject: SynthFace_08
  demo_wav_path: data/synth/wav/SynthFace_08_sentence21.wav
  demo_output_path: demo/output/
  demo_npy_save_folder: demo/npy/
  fps: 30
  background_black: True
