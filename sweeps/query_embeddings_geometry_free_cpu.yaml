# @package _global_
# CPU twin of Table 2 (right) with the geometry-free CPU recipe (trainability=pretrained_encoder,
# docs/trainability.md). The azimuth-bias twin is query_embeddings_cpu.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 2 min (cached)
#   python src/train.py -m sweep=query_embeddings_geometry_free_cpu logger=csv    # 12 points, about 2 h on 2 cores (10 min a point, two at a time)
#   python src/report.py multirun/query_embeddings_geometry_free_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/query_embeddings_geometry_free_cpu.yaml
defaults:
  - override /trainability: pretrained_encoder
sweep_name: query_embeddings_geometry_free_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml).

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2
      query: coords_radial,coords,fourier,learned
