# Multi-GPU DDP on one node (trainer.devices=N); SLURM: see launcher=slurm.
defaults:
  - default
accelerator: gpu
devices: -1
strategy: ddp
sync_batchnorm: true
precision: bf16-mixed
