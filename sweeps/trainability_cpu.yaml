# @package _global_
# The trainability options of the CPU demo (docs/trainability.md): the paper's three settings,
# each option alone, azimuth bias + latent init std (the CPU default), and all three, 2 seeds, a
# fixed number of steps per point so the learning curves compare step for step.
#   python src/train.py -m sweep=trainability_cpu        # 12 points, about 70 min on 2 cores
#   python src/report.py multirun/trainability_cpu
defaults:
  - override /conventions: v1   # the conventions its table in docs/results/ was measured with
sweep_name: trainability_cpu
run_test: false
trainer:
  max_steps: 1200
  val_check_interval: 200
  limit_val_batches: 25

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      trainability: paper,init_std,residual,azimuth,azimuth_std,all
      seed: 0,1
