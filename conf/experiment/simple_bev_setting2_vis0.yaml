# @package _global_
# Simple-BEV (camera only) on nuScenes Setting 2 (100 m x 100 m at 0.5 m), vis > 0 %: not in LaRa's
# Table 1 (its own paper: 47.4 at 448 x 800 with ResNet-101, on its own labels). The official code's
# recipe (official code: train_nuscenes.py defaults, train.sh), on this framework's labels, metric and
# data pipeline (docs/baselines.md).
# Run:  python src/train.py data.dataroot=/path/to/nuscenes experiment=simple_bev_setting2_vis0
defaults:
  - override /data: nuscenes
  - override /grid: setting2
  - override /encoder: simple_bev_resnet101   # ResNet-101 (torchvision weights) layer2 + layer3 fused to 512
  - override /model: simple_bev
  - override /trainability: paper   # LaRa's trainability changes are not this model's (and no pretrained CPU encoder)

name: simple_bev_setting2_vis0
data:
  image_size: [448, 800]   # (official code: final_dim (224, 400) x res_scale 2)
  batch_size: 8            # (official code: batch_size 8)
  total_batch: 40          # (official code: grad_acc 5: 40 samples per step)
model:
  feature_channels: 128    # (official code: latent_dim); z bounds and Z = 8 as conf/model/simple_bev.yaml
  bev_channels: 128        # (official code: bev_compressor)
  decoder_width: 64        # (official code: Decoder, ResNet-18 widths)
optim:
  lr: 3.0e-4               # (official code: AdamW lr 3e-4)
  weight_decay: 1.0e-7     # (official code)
  pos_weight: 2.13         # (official code: SimpleLoss pos_weight 2.13)
scheduler:
  name: one_cycle          # (official code: OneCycleLR, pct_start 0.05, linear, torch's div factors)
  warmup_steps: 0
  one_cycle: {pct_start: 0.05, div_factor: 25.0, final_div_factor: 1.0e4, anneal_strategy: linear}
metrics:
  distance_bands: [[0, 20], [20, 35], [35, 50]]
max_minutes: null
matmul_precision: highest
trainer:
  max_epochs: -1
  max_steps: 25000         # (official code: train.sh max_iters 25000)
  precision: 32
  gradient_clip_val: 5.0   # (official code: clip_grad_norm_ 5.0)
  log_every_n_steps: 50
