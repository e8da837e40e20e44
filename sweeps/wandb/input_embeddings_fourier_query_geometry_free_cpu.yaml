# W&B sweep equivalent of sweeps/input_embeddings_fourier_query_geometry_free_cpu.yaml (same grid; tests keep the two in step).
#   wandb sweep sweeps/wandb/input_embeddings_fourier_query_geometry_free_cpu.yaml          # prints <entity>/<project>/<sweep id>
#   wandb agent <entity>/<project>/<sweep id>   # run on as many machines as you like
# Each agent run is a single `python src/train.py sweep=... key=value` run (no -m), logged online.
program: src/train.py
project: lara-lab  # = logger.project (conf/logger/wandb.yaml): the agent logs to the sweep's project
method: grid
metric:
  name: best/val/iou  # summary key: val/iou of the best validation (lara.training.callbacks)
  goal: maximize
parameters:
  input_emb:
    values: [rays, cam_idx_fourier, fourier]
  seed:
    values: [0, 1, 2]
command:
  - ${env}
  - python
  - ${program}
  - sweep=input_embeddings_fourier_query_geometry_free_cpu
  - logger=wandb
  - logger.mode=online
  - ${args_no_hyphens}
