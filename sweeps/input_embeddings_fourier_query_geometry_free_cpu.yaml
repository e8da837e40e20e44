# @package _global_
# Table 2 (left) with the geometry-free CPU recipe and Fourier BEV queries instead of the default
# coordinates + radial distance. With the default queries, whether a model leaves the constant map
# within 3,000 steps depends on the seed (docs/geometry_free_ablations.md); Fourier queries learnt on every
# seed of query_embeddings_geometry_free_cpu. This sweep asks whether the input-embedding ranking
# holds when every seed learns. Its rays points are the same configs as that sweep's query=fourier
# points.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 2 min (cached)
#   python src/train.py -m sweep=input_embeddings_fourier_query_geometry_free_cpu logger=csv    # 9 points, about 1 h 30 min on 2 cores, two at a time (17-23 min a point)
#   python src/report.py multirun/input_embeddings_fourier_query_geometry_free_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/input_embeddings_fourier_query_geometry_free_cpu.yaml
defaults:
  - override /trainability: pretrained_encoder
  - override /query: fourier
sweep_name: input_embeddings_fourier_query_geometry_free_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml).

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2
      input_emb: rays,cam_idx_fourier,fourier
