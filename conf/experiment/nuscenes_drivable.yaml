# @package _global_
# Supplementary "driveable area" table: a model trained for the drivable area alone (no
# multi-tasking, as CVT and LaRa do), paper hyper-parameters, Setting 2 grid (CVT's 200 x 200).
# Reported drivable IoU: 75.2 (LaRa), 74.3 (CVT). CVT's "road" is the map expansion's lane +
# road_segment; ours is the expansion's drivable_area layer, or the v1.0 semantic-prior mask
# when no expansion is installed (see docs/nuscenes.md), so expect a few points of difference.
# Run:  python src/train.py data=nuscenes data.dataroot=/path/to/nuscenes experiment=nuscenes_drivable trainer=ddp trainer.devices=4
defaults:
  - paper_setting2_vis0

name: nuscenes_drivable
data:
  tasks: [drivable]
# (paper, supplementary: the learning rate divided by 10 after 15 epochs)
scheduler: {name: step, warmup_steps: 0, step_size_epochs: 15, gamma: 0.1}
