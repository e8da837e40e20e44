# @package _global_
# Paper Table 1 / Table 2 reference: nuScenes Setting 2 (100 m x 100 m at 0.5 m), vis > 0 %.
# Reported vehicle IoU: 35.4 (LaRa), 32.1 (Lift-Splat). Paper recipe: 4 GPUs x batch 2 = total
# batch 8, 30 epochs, AdamW lr 5e-4 constant, weight decay 1e-7, EfficientNet-B4 ImageNet-pretrained,
# fp32. Where the paper and the official code disagree this follows the official code (comments
# say which; docs/paper_fidelity.md has the table). A choice given on the command line wins; the
# run then says at start which keys left the recipe and records them in metrics.json.
# Run:  python src/train.py data=nuscenes data.dataroot=/path/to/nuscenes experiment=paper_setting2_vis0 trainer=ddp trainer.devices=4
defaults:
  - override /data: nuscenes
  - override /grid: setting2
  - override /encoder: tf_efficientnet_b4   # the official code's TF-ported B4 weights and "same" padding
  - override /trainability: paper   # latents N(0, 0.02), non-residual decoder, no azimuth bias

name: paper_setting2_vis0
# data=nuscenes holds the paper's images and labels: 224 x 480, vis > 0 %, the official code's box
# raster, batch 2 per device. Keys train.yaml sets for the CPU demo are pinned here at the paper's values.
data:
  total_batch: 8           # (paper: 4 GPUs x 2); other device counts accumulate gradients to reach it
embed_dim: 128             # MLP_ray width (paper: 128)
latents:
  N: 256                   # (paper: 256)
  M: 256                   # (official code: 256)
  L: 4                     # (official code: 4)
  cross_heads: 32          # (paper: 32)
  self_heads: 16           # (official code: 16)
  mlp_ratio: 1.0           # (official code: MLP hidden width = d_model)
decoder:
  heads: 16                # (official code: 16)
  query_dim: 256           # MLP_bev width (official code: 256; paper: 128)
  query_downsample: 1      # one query per cell (official code)
  bev_cnn_width: 64        # (official code: the Lift-Splat BEV CNN, 64)
optim:
  lr: 5.0e-4               # (paper: 5e-4; official code later: 1e-3)
  weight_decay: 1.0e-7     # (paper: 1e-7; official code later: 1e-5)
  pos_weight: 2.13         # (official code: from Lift-Splat)
scheduler: {name: constant, warmup_steps: 0}   # (paper: constant; official code later: StepLR 20 epochs x 0.1)
# The official code's later recipe instead: optim_recipe=official_code (conf/optim_recipe/).
metrics:
  distance_bands: [[0, 20], [20, 35], [35, 50]]
max_minutes: null
matmul_precision: highest  # true fp32 (paper: fp32 on V100s); matmul_precision=high allows TF32 on Ampere+
trainer:
  max_epochs: 30           # (paper: 30)
  max_steps: -1
  precision: 32            # (paper: fp32); trainer=gpu/ddp default to bf16
  gradient_clip_val: null  # (official code: none)
  sync_batchnorm: true     # (official code: trainer/ddp.yaml, 4 GPUs with SyncBatchNorm: batch norm over the 8 samples)
  log_every_n_steps: 50
