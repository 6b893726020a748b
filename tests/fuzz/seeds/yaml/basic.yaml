DATA:
  dataset: vocaset
  train_subjects: A B C
TRAIN:
  train_gpu: [0]
  base_lr: 0.0001
  save_path:
  StepLR: True
