# @package _global_
# CPU twin of Fig. 3 on SimScenes: sensitivity to the self-attention layers L around the CPU demo model.
#   python src/train.py -m sweep=sensitivity_L_cpu             # 8 points, about 110 min on 2 cores
sweep_name: sensitivity_L_cpu
max_minutes: 11                  # fit budget per point: 110 min / 8 points, minus start-up and test
trainer:
  limit_val_batches: 16

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      latents.L: 1,2,3,4
      seed: 0,1
