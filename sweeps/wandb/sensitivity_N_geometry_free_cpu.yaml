# W&B sweep equivalent of sweeps/sensitivity_N_geometry_free_cpu.yaml (same grid; tests keep the two in step).
#   wandb sweep sweeps/wandb/sensitivity_N_geometry_free_cpu.yaml          # prints <entity>/<project>/<sweep id>
#   wandb agent <entity>/<project>/<sweep id>   # run on as many machines as you like
# Each agent run is a single `python src/train.py sweep=... key=value` run (no -m), logged online.
program: src/train.py
project: lara-lab  # = logger.project (conf/logger/wandb.yaml): the agent logs to the sweep's project
method: grid
metric:
  name: best/val/iou  # summary key: val/iou of the best validation (lara.training.callbacks)
  goal: maximize
parameters:
  latents.N:
    values: [32, 128, 256]
  seed:
    values: [0, 1, 2]
command:
  - ${env}
  - python
  - ${program}
  - sweep=sensitivity_N_geometry_free_cpu
  - logger=wandb
  - logger.mode=online
  - ${args_no_hyphens}
