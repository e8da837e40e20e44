# @package _global_
# CPU twin of Table 2 (right) on SimScenes with the CPU demo model.
#   python src/train.py -m sweep=query_embeddings_cpu             # 8 points, about 110 min on 2 cores
sweep_name: query_embeddings_cpu
max_minutes: 11                  # fit budget per point: 110 min / 8 points, minus start-up and test
trainer:
  limit_val_batches: 16

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      query: coords_radial,coords,fourier,learned
      seed: 0,1
