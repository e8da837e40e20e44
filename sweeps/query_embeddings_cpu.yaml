# @package _global_
# CPU twin of Table 2 (right) on SimScenes with the CPU demo model.
#   python src/train.py -m sweep=query_embeddings_cpu             # 8 points, about 80 min on 2 cores
sweep_name: query_embeddings_cpu
# Each point trains the CPU demo as `python src/train.py` does (same steps, full val and test
# splits), so every point compares step for step with the default run; max_minutes is only a
# safety cap (110 min / points) for a slow machine: a capped point says so in its final step.
max_minutes: 13

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      query: coords_radial,coords,fourier,learned
      seed: 0,1
