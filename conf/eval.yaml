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
  num_samples: null        # evaluate the first N samples of the split instead of the checkpoint's
                           # data.num_val / num_test (SimScenes: samples are fixed by their index, so
                           # the first 200 are the training run's own 200; nuScenes splits are fixed)

malloc: auto               # keep | system | auto, as in conf/train.yaml: glibc keeps freed memory in the process
                           # (the paper model's evaluation forward on the 2-core CPU 0.68x, docs/performance.md); no value changes

hydra:
  callbacks:
    output_dir_check:    # an unwritable output dir is named in one line
      _target_: lara.config_checks.OutputDirCheck
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S_%f}
