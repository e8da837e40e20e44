# W&B sweep equivalent of sweeps/input_embeddings.yaml (same grid; tests keep the two in step).
# Total batch 8, from the paper experiment (data.total_batch; gradient accumulation on any device count).
#   wandb sweep sweeps/wandb/input_embeddings.yaml          # prints <entity>/<project>/<sweep id>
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
  input_emb:
    values: [rays, rays_cam_idx_fourier, cam_idx_fourier, fourier, petr]
  seed:
    values: [0, 1, 2]
command:
  - ${env}
  - python
  - ${program}
  - sweep=input_embeddings
  - logger=wandb
  - logger.mode=online
  - ${args_no_hyphens}
