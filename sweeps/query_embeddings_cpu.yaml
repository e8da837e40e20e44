# @package _global_
# CPU twin of Table 2 (right) on SimScenes with the CPU demo model.
#   python src/train.py -m sweep=query_embeddings_cpu             # 8 points, about 80 min on 2 cores
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/query_embeddings_cpu.yaml
defaults:
  - override /experiment: cpu_demo_v1   # the CPU demo these tables were measured with
sweep_name: query_embeddings_cpu
# Each point trains the CPU demo model (full val and test splits) for its 3,000 steps (trainer/default.yaml).

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      query: coords_radial,coords,fourier,learned
      seed: 0,1
