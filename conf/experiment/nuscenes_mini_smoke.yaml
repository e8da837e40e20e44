# @package _global_
# Smoke test for people with only nuScenes v1.0-mini (10 scenes, 404 keyframes): a small model,
# a few steps on the CPU, mini_train -> mini_val. It checks the pipeline, not the paper numbers.
# Run:  python src/train.py data=nuscenes data.dataroot=/path/to/nuscenes-mini experiment=nuscenes_mini_smoke
defaults:
  - override /data: nuscenes
  - override /grid: setting2
  - override /logger: none
  - override /trainer: cpu
  - override /trainability: azimuth_std   # a pipeline check: no SimScenes encoder pretraining

name: nuscenes_mini_smoke
data:
  version: v1.0-mini
  image_size: [112, 240]     # half the paper's 224 x 480 (same crop of the sky)
  num_workers: 0
  pin_memory: false
embed_dim: 32
latents: {N: 32, M: 64, L: 1, cross_heads: 1, self_heads: 2}
decoder: {heads: 2, query_dim: 32, query_downsample: 4, bev_cnn_width: 16}
scheduler: {warmup_steps: 2}
metrics:
  distance_bands: [[0, 20], [20, 35], [35, 50]]
trainer:
  max_epochs: 1
  max_steps: 10
  limit_val_batches: 4
  limit_test_batches: 4
  log_every_n_steps: 1
