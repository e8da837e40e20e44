# @package _global_
# The geometry-free CPU recipe whose seeds agree (docs/trainability.md, "The residual decoder at lr
# 1e-3"): trainability=pretrained_encoder (the encoder pretrained on SimScenes vehicle masks,
# latents std 1.0, no azimuth bias) with the residual decoder (each BEV cell starts as its own query
# embedding, so cells differ from the first step without any calibration) and AdamW at 1e-3 instead
# of 2e-3 (at 2e-3 one seed in three stayed at IoU 0). No calibration reaches the model outside its
# embeddings. The pretrained encoder is cached: `python src/pretrain_encoder.py` makes it (about 3 min
# on 2 cores), or the first run that finds none does.
# An experiment that sets its own optim.lr (the paper's) is refused beside it, naming the key: say
# optim.lr=... on the command line to choose.
defaults:
  - pretrained_encoder
  - _self_
decoder: {residual: true}
optim: {lr: 1.0e-3}
