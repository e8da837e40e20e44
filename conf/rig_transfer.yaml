# Rig transfer: evaluate every finished run of a sweep on changed camera rigs, one table.
#   python src/rig_transfer.py sweep_dir=multirun/input_embeddings_cpu
# Add a condition:    '+conditions.noise_5deg={extrinsic_noise_deg: 5.0}'
# Remove one:         '~conditions.raised'   (e.g. for nuScenes runs, which have no data.rig)
defaults:
  - trainer: default
  - _self_

sweep_dir: ???             # a multirun dir written by src/train.py -m
split: test                # val | test
checkpoint: best           # best (by val IoU) | last
noise_seed: 0              # every run sees the same calibration noise
progress: true             # progress bar over the evaluations
min_reference_iou: 0.01    # runs below this IoU (fraction) under the first condition: left out of the change table
docs_dir: null             # also write <docs_dir>/<sweep>_rig_transfer.md (e.g. docs/results)

# name: {about, data (keys merged into the run's data config), drop_cameras, extrinsic_noise_deg}.
# The first condition is the reference of the "change from" table.
conditions:
  nominal:
    about: the training rig
  shifted:
    about: "every camera 0.5 m forward and 0.2 m left (new images, calibration known)"
    data: {rig: shifted}
  raised:
    about: "every camera 0.6 m higher and pitched 2 deg down (new images, calibration known)"
    data: {rig: raised}
  calib_noise_2deg:
    about: "same images, calibration wrong by a random yaw / pitch / roll of std 2 deg"
    extrinsic_noise_deg: 2.0
  no_cam_back:
    about: CAM_BACK removed
    drop_cameras: [CAM_BACK]

hydra:
  run:
    dir: ${sweep_dir}/rig_transfer
  output_subdir: null      # no .hydra/ here: src/report.py would read it as an unfinished sweep point
