# W&B sweep equivalent of sweeps/geometry_free_search_cpu.yaml (same grid; tests keep the two in step).
# Pretrain the encoder first on every machine that runs an agent: python src/pretrain_encoder.py
#   wandb sweep sweeps/wandb/geometry_free_search_cpu.yaml      # prints <entity>/<project>/<sweep id>
#   wandb agent <entity>/<project>/<sweep id>   # run on as many machines as you like
# Each agent run is a single `python src/train.py sweep=... key=value` run (no -m), logged online.
program: src/train.py
project: lara-lab  # = logger.project (conf/logger/wandb.yaml): the agent logs to the sweep's project
method: grid
metric:
  name: best/val/iou  # summary key: val/iou of the best validation (lara.training.callbacks)
  goal: maximize
parameters:
  seed:
    values: [0, 1]
  trainability:
    values: [azimuth_curriculum, latent_competition, orthogonal_temperature, pretrained_encoder, sharp_attention, azimuth_curriculum_logit_scale]
  input_emb:
    values: [rays, fourier]
command:
  - ${env}
  - python
  - ${program}
  - sweep=geometry_free_search_cpu
  - logger=wandb
  - logger.mode=online
  - ${args_no_hyphens}
