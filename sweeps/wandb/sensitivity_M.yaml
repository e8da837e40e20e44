# W&B sweep equivalent of sweeps/sensitivity_M.yaml (same grid; tests keep the two in step).
# Total batch 8, from the paper experiment (data.total_batch; gradient accumulation on any device count).
#   wandb sweep sweeps/wandb/sensitivity_M.yaml          # prints <entity>/<project>/<sweep id>
#   wandb agent <entity>/<project>/<sweep id>   # run on as many machines as you like
# Each agent run is a single `python src/train.py sweep=... key=value` run (no -m), logged online.
program: src/train.py
project: lara-lab  # = logger.project (conf/logger/wandb.yaml): the agent logs to the sweep's project
method: grid
metric:
  name: best/val/iou  # summary key: val/iou of the best validation (lara.training.callbacks)
  goal: maximize
parameters:
  experiment:
    values: [paper_setting2_vis0]
  latents.M:
    values: [128, 256, 512]
  seed:
    values: [0, 1, 2]
command:
  - ${env}
  - python
  - ${program}
  - sweep=sensitivity_M
  - logger=wandb
  - logger.mode=online
  - ${args_no_hyphens}
