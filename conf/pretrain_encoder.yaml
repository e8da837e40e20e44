# Pretrain the image encoder once on SimScenes per-camera vehicle masks (docs/trainability.md):
#   python src/pretrain_encoder.py        # the CPU encoder; a few minutes on 2 cores, printed at the end
# The checkpoint is cached under encoder_pretraining.cache_dir at a path keyed by the encoder and
# encoder_pretraining settings: a second call finds it. `python src/train.py trainability=pretrained_encoder`
# loads the checkpoint of the same settings (pass the same encoder=... / encoder_pretraining.*=... overrides).
defaults:
  - encoder: cpu
  - encoder_pretraining: vehicle_masks
  - _self_

hydra:
  run:
    dir: outputs/pretrain_encoder/${now:%Y-%m-%d}/${now:%H-%M-%S_%f}
  job_logging:
    root:
      level: INFO
