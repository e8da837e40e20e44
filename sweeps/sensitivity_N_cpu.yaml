# @package _global_
# CPU twin of Fig. 3 on SimScenes: sensitivity to the number of latents N around the CPU demo model.
#   python src/train.py -m sweep=sensitivity_N_cpu             # 8 points, about 110 min on 2 cores
sweep_name: sensitivity_N_cpu
max_minutes: 11                  # fit budget per point: 110 min / 8 points, minus start-up and test
trainer:
  limit_val_batches: 16

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      latents.N: 32,64,128,256
      seed: 0,1
