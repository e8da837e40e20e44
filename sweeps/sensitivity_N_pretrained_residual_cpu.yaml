# @package _global_
# CPU twin of Fig. 3 (number of latents N) with the geometry-free CPU recipe whose seeds agree
# (trainability=pretrained_residual: the pretrained encoder, the residual decoder, AdamW 1e-3;
# docs/trainability.md). The values a user sweeps with `-m latents.N=64,128,256,512`, around the CPU demo's N = 128; larger N costs more per step.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 3 min (cached)
#   python src/train.py -m sweep=sensitivity_N_pretrained_residual_cpu logger=csv    # 12 points, 9 trained (3 copied from the input-embedding sweep when it has them)
#   python src/report.py multirun/sensitivity_N_pretrained_residual_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_N_pretrained_residual_cpu.yaml
defaults:
  - override /trainability: pretrained_residual
sweep_name: sensitivity_N_pretrained_residual_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml), no bias at any step.
# Its latents.N=128 points are the input-embedding sweep's `rays` points (same config, seed by seed): a point
# finds that sweep's finished run and takes a copy instead of training it again (lara.training.shared_runs;
# the page says which runs were copied); a point with no such run trains as any other.
reuse_runs_from: [multirun/input_embeddings_pretrained_residual_cpu, docs/results/runs/input_embeddings_pretrained_residual_cpu]

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2                 # first: every value of seed 0 finishes before seed 1 starts
      latents.N: 64,128,256,512
