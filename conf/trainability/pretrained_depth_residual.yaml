# @package _global_
# trainability=pretrained_residual with the stronger encoder pretraining (encoder_pretraining=
# vehicle_masks_depth: every training sample, 3,000 steps, the log depth of each pixel as a second
# target beside the vehicle masks; docs/trainability.md, "A stronger encoder pretraining"). Depth is a
# pretraining target only: no calibration reaches the BEV model outside its embeddings. The encoder
# is cached under its own key: `python src/pretrain_encoder.py encoder_pretraining=vehicle_masks_depth`
# makes it (about 5.5 min on 2 cores), or the first run that finds none does.
defaults:
  - pretrained_residual
  - override /encoder_pretraining: vehicle_masks_depth
  - _self_
