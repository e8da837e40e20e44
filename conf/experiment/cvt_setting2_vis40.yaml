# @package _global_
# Paper Table 1: CVT on nuScenes Setting 2 (100 m x 100 m at 0.5 m), vis > 40 %: 36.0 (as LaRa's paper
# reports it). The official code's recipe (official code: config/config.yaml, config/model/cvt.yaml,
# config/experiment/cvt_nuscenes_vehicle.yaml, whose released grid is this one), on this framework's
# labels, metric and data pipeline (docs/baselines.md). Without the official centre-heatmap head.
# Run:  python src/train.py data.dataroot=/path/to/nuscenes experiment=cvt_setting2_vis40
defaults:
  - override /data: nuscenes
  - override /grid: setting2
  - override /encoder: cvt_efficientnet_b4   # EfficientNet-B4 (TF weights), two unfused maps at strides 4 and 16
  - override /model: cvt
  - override /trainability: paper   # LaRa's trainability changes are not this model's (and no pretrained CPU encoder)

name: cvt_setting2_vis40
data:
  min_visibility: 2        # vis > 40 % (official code: visibility_metrics; CVT's labels); 224 x 480 images as data=nuscenes
  batch_size: 4            # (official code: loader.batch_size 4)
  total_batch: 4
model:
  dim: 128                 # (official code: encoder.dim)
  middle: [2, 2]           # (official code: encoder.middle)
  dim_head: 32             # (official code: cross_view.dim_head)
  decoder_blocks: [128, 128, 64]  # (official code: decoder.blocks; 25 x 25 queries for 200 x 200)
  dim_last: 64             # (official code: dim_last); 4 heads, qkv bias, skip, sigma 1, residual x2 decoder as conf/model/cvt.yaml
optim:
  lr: 4.0e-3               # (official code: AdamW lr 4e-3)
  weight_decay: 1.0e-7     # (official code)
  pos_weight: 2.13         # (official code: default_loss's BCE pos_weight... its focal loss aside: docs/baselines.md)
scheduler:
  name: one_cycle          # (official code: OneCycleLR over max_steps)
  warmup_steps: 0
  one_cycle: {pct_start: 0.3, div_factor: 10.0, final_div_factor: 10.0, anneal_strategy: cos}
metrics:
  distance_bands: [[0, 20], [20, 35], [35, 50]]
max_minutes: null
matmul_precision: highest
trainer:
  max_epochs: -1
  max_steps: 30001         # (official code: trainer.max_steps)
  precision: 32            # (official code)
  gradient_clip_val: 5.0   # (official code)
  log_every_n_steps: 50
