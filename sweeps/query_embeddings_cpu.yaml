# @package _global_
# CPU twin of Table 2 (right) on SimScenes with the CPU demo model.
#   python src/train.py -m sweep=query_embeddings_cpu             # 8 points, about 80 min on 2 cores
sweep_name: query_embeddings_cpu
# Each point trains the CPU demo model (full val and test splits) for 3,000 steps.
# The README's table of this sweep was measured with the CPU demo of the time: 3,000 steps and a
# residual decoder (now 2,500 steps and `decoder.residual: false` by default), pinned so that
# this command reproduces that table. Delete them to sweep around the current default.
trainer:
  max_steps: 3000
decoder: {residual: true}

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      query: coords_radial,coords,fourier,learned
      seed: 0,1
