# @package _global_
# A few training steps on tiny SimScenes data and a tiny model: for tests and smoke checks (~10-30 s).
defaults:
  - override /logger: none
  - override /trainer: cpu
  - override /trainability: azimuth_std   # the tests' tiny runs: no encoder pretraining

name: tiny
grid:
  x_min: -10.0
  x_max: 10.0
  y_min: -10.0
  y_max: 10.0
  resolution: 1.0
data:
  image_size: [32, 64]
  num_train: 8
  num_val: 4
  num_test: 4
  batch_size: 2
  cache_dir: null
embed_dim: 16
latents: {N: 8, M: 32, L: 1, cross_heads: 1, self_heads: 2}
decoder: {heads: 2, query_dim: 32, query_downsample: 2, bev_cnn_width: 8}
scheduler: {warmup_steps: 2}
metrics:
  distance_bands: [[0, 5], [5, 15]]
trainer:
  max_epochs: 1
  max_steps: 4
  log_every_n_steps: 1
  enable_progress_bar: false
