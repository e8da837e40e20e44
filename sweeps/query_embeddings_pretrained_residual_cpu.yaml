# @package _global_
# CPU twin of Table 2 (right) with the geometry-free CPU recipe whose seeds agree
# (trainability=pretrained_residual: the pretrained encoder, the residual decoder, AdamW 1e-3;
# docs/trainability.md). The paper's four rows on 5 seeds.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 3 min (cached)
#   python src/train.py -m sweep=query_embeddings_pretrained_residual_cpu logger=csv    # 20 points
#   python src/report.py multirun/query_embeddings_pretrained_residual_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/query_embeddings_pretrained_residual_cpu.yaml
defaults:
  - override /trainability: pretrained_residual
sweep_name: query_embeddings_pretrained_residual_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml), no bias at any step.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2,3,4                 # first: every value of seed 0 finishes before seed 1 starts
      query: coords_radial,coords,fourier,learned
