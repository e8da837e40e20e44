# @package _global_
# The image encoder pretrained on SimScenes per-camera vehicle masks (python src/pretrain_encoder.py,
# cached), latents std 1.0, no azimuth bias.
defaults:
  - /encoder_pretraining: vehicle_masks
latents: {init_std: 1.0}
