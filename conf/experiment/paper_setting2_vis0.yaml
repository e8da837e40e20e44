# @package _global_
# Paper Table 1 / Table 2 reference: nuScenes Setting 2 (100 m x 100 m at 0.5 m), vis > 0 %.
# Reported vehicle IoU: 35.4 (LaRa), 32.1 (Lift-Splat). Paper recipe: 4 GPUs x batch 2, 30 epochs,
# AdamW lr 5e-4 constant, weight decay 1e-7, EfficientNet-B4 ImageNet-pretrained, fp32.
# Run:  python src/train.py data=nuscenes data.dataroot=/path/to/nuscenes experiment=paper_setting2_vis0 trainer=ddp trainer.devices=4
defaults:
  - override /data: nuscenes
  - override /grid: setting2
  - override /encoder: efficientnet_b4

name: paper_setting2_vis0
data:
  image_size: [224, 480]
  min_visibility: 1
  batch_size: 2            # per GPU; x 4 GPUs = the paper's 8
  num_workers: 4
embed_dim: 128
latents: {N: 256, M: 256, L: 4, cross_heads: 32, self_heads: 16, init_std: 0.02, mlp_ratio: 1.0}
decoder: {heads: 16, residual: false, query_dim: 256, query_downsample: 1, bev_cnn_width: 64}
azimuth_bias: {kappa: 0.0, learned: false, fade_steps: 0}
optim: {lr: 5.0e-4, weight_decay: 1.0e-7, pos_weight: 2.13}
scheduler: {name: constant, warmup_steps: 0}
metrics:
  distance_bands: [[0, 20], [20, 35], [35, 50]]
max_minutes: null
trainer:
  max_epochs: 30
  max_steps: -1
  precision: 32            # the paper trained in fp32; trainer=gpu/ddp default to bf16
  gradient_clip_val: null
  log_every_n_steps: 50
