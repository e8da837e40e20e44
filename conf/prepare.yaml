# Build the nuScenes label cache once (see docs/nuscenes.md):
#   python src/prepare.py data=nuscenes data.dataroot=/path/to/nuscenes data.version=v1.0-trainval grid=setting2
# Re-running resumes an interrupted run and reuses every label file that verifies.
defaults:
  - data: nuscenes
  - grid: setting2
  - _self_

progress: true             # tqdm progress bar

hydra:
  run:
    dir: outputs/prepare/${now:%Y-%m-%d}/${now:%H-%M-%S_%f}
