# Evaluate a checkpoint written by src/train.py. The model config (and, unless you pick
# `data=` / `grid=` here, the data config) come from the checkpoint itself.
defaults:
  - data: null
  - grid: null
  - trainer: default
  - _self_

ckpt_path: ???
split: test                # val | test
eval:
  drop_cameras: []         # e.g. [CAM_BACK]: those cameras are removed from every sample
  extrinsic_noise_deg: 0.0 # std of a random yaw/pitch/roll added to each camera's calibration
  noise_seed: 0

hydra:
  callbacks:
    output_dir_check:    # an unwritable output dir is named in one line
      _target_: lara.config_checks.OutputDirCheck
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S_%f}
