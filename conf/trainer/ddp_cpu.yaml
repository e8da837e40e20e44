# Two CPU processes with the gloo backend: tests DDP without GPUs.
defaults:
  - default
accelerator: cpu
devices: 2
strategy: ddp
sync_batchnorm: false     # torch SyncBatchNorm needs GPUs; on CPU each process keeps its own BN statistics
precision: 32
