# @package _global_
# CPU twin of Table 2 (left) with the geometry-free CPU recipe whose seeds agree
# (trainability=pretrained_residual: the pretrained encoder, the residual decoder, AdamW 1e-3;
# docs/trainability.md). No bias or prior carries calibration at any step: the only camera geometry
# a model has comes through its input embedding. The paper's four rows on 5 seeds; the other
# embeddings on 3 seeds into the same dir:
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 3 min (cached)
#   python src/train.py -m sweep=input_embeddings_pretrained_residual_cpu logger=csv    # 20 points
#   python src/train.py -m sweep=input_embeddings_pretrained_residual_cpu logger=csv input_emb=plucker,petr,cam_idx seed=0,1,2
#   python src/report.py multirun/input_embeddings_pretrained_residual_cpu --docs docs/results
#   python src/attention.py sweep_dir=multirun/input_embeddings_pretrained_residual_cpu docs_dir=docs/results   # MSE on overlaps
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/input_embeddings_pretrained_residual_cpu.yaml
defaults:
  - override /trainability: pretrained_residual
sweep_name: input_embeddings_pretrained_residual_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml), no bias at any step.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2,3,4             # first: every embedding of seed 0 finishes before seed 1 starts
      input_emb: rays,rays_cam_idx_fourier,cam_idx_fourier,fourier
