# @package _global_
# CPU twin of Table 2 (right) with the geometry-free CPU recipe whose seeds agree
# (trainability=pretrained_residual: the pretrained encoder, the residual decoder, AdamW 1e-3;
# docs/trainability.md). The paper's four rows on 5 seeds.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 3 min (cached)
#   python src/train.py -m sweep=query_embeddings_pretrained_residual_cpu logger=csv    # 20 points, 15 trained (5 copied from the input-embedding sweep when it has them)
#   python src/report.py multirun/query_embeddings_pretrained_residual_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/query_embeddings_pretrained_residual_cpu.yaml
defaults:
  - override /trainability: pretrained_residual
sweep_name: query_embeddings_pretrained_residual_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml), no bias at any step.
# Its query=coords_radial points are the input-embedding sweep's `rays` points (same config, seed by seed): a point
# finds that sweep's finished run and takes a copy instead of training it again (lara.training.shared_runs;
# the page says which runs were copied); a point with no such run trains as any other.
reuse_runs_from: [multirun/input_embeddings_pretrained_residual_cpu, docs/results/runs/input_embeddings_pretrained_residual_cpu]

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2,3,4                 # first: every value of seed 0 finishes before seed 1 starts
      query: coords_radial,coords,fourier,learned
