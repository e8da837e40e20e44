# @package _global_
# Paper Table 1: Lift-Splat on nuScenes Setting 2 (100 m x 100 m at 0.5 m), vis > 0 %: 32.1 (as LaRa's
# paper reports it). The official code's recipe (official code: src/train.py), on this framework's
# labels, metric and data pipeline (the same as every model's: docs/baselines.md).
# Run:  python src/train.py data.dataroot=/path/to/nuscenes experiment=lift_splat_setting2_vis0
defaults:
  - override /data: nuscenes
  - override /grid: setting2
  - override /encoder: lss_efficientnet_b0   # EfficientNet-B0 (TF weights) to strides 16 + 32, fused to 512
  - override /model: lift_splat
  - override /trainability: paper   # LaRa's trainability changes are not this model's (and no pretrained CPU encoder)

name: lift_splat_setting2_vis0
data:
  image_size: [128, 352]   # (official code: final_dim; its evaluation crop keeps rows 48..176 of the 198, ours the bottom 128)
  batch_size: 4            # (official code: bsz 4, one GPU)
  total_batch: 4
model:
  bev_width: 64            # (official code: BevEncode); depth bins, camC 64 and z bounds as conf/model/lift_splat.yaml
optim:
  lr: 1.0e-3               # (official code: Adam lr 1e-3)
  weight_decay: 1.0e-7     # (official code: Adam's L2 1e-7; ours AdamW's decoupled 1e-7, no measurable difference at 1e-7)
  pos_weight: 2.13         # (official code)
scheduler: {name: constant, warmup_steps: 0}   # (official code: none)
metrics:
  distance_bands: [[0, 20], [20, 35], [35, 50]]
max_minutes: null
matmul_precision: highest  # fp32, as the official code
trainer:
  max_epochs: 30           # the official code runs until stopped (nepochs 10000) and keeps the best validation: LaRa's 30 here
  max_steps: -1
  precision: 32
  gradient_clip_val: 5.0   # (official code: max_grad_norm 5.0)
  log_every_n_steps: 50
