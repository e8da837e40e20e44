# @package _global_
# SLURM (hydra-submitit-launcher): one job per sweep point, each a multi-GPU DDP run with one
# task per GPU (Lightning reads the SLURM environment and sets up the process group).
#   python src/train.py -m sweep=input_embeddings data.dataroot=/path/to/nuscenes launcher=slurm \
#     trainer.devices=4 hydra.launcher.nodes=1 hydra.launcher.partition=gpu hydra.launcher.timeout_min=900
# The command returns when every job has finished; logs and job scripts go to <sweep dir>/.submitit/.
defaults:
  - override /hydra/launcher: submitit_slurm
  - override /trainer: ddp

trainer:
  devices: 4                     # GPUs per node = SLURM tasks per node
  num_nodes: ${hydra:launcher.nodes}

hydra:
  launcher:
    partition: null              # your cluster's GPU partition
    nodes: 1
    tasks_per_node: ${trainer.devices}
    gpus_per_node: ${trainer.devices}
    cpus_per_task: 8             # data-loader workers per GPU process
    mem_gb: null                 # null: the partition's default
    timeout_min: 720             # the paper's 30 epochs took about 11 h on 4 V100
    account: null
    qos: null
    # Requeue (docs/resume.md): submitit asks SLURM for USR2 signal_delay_s before the time limit;
    # the run writes last.ckpt after its current batch, submitit requeues the job and the requeued
    # job continues the point from last.ckpt. Time-outs are requeued up to max_num_timeout times
    # (preemptions that send USR2 always are); then the point stays interrupted until the sweep
    # is re-run. signal_delay_s covers a validation, one batch and writing last.ckpt.
    max_num_timeout: 3
    signal_delay_s: 300
    additional_parameters:
      requeue: true              # sbatch --requeue: SLURM may requeue it (preemption, node failure)
    setup: null                  # shell lines before the job, e.g. ["source .venv/bin/activate"]
