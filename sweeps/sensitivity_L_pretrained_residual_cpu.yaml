# @package _global_
# CPU twin of Fig. 3 (self-attention layers L) with the geometry-free CPU recipe whose seeds agree
# (trainability=pretrained_residual: the pretrained encoder, the residual decoder, AdamW 1e-3;
# docs/trainability.md). Around the CPU demo's L = 2.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 3 min (cached)
#   python src/train.py -m sweep=sensitivity_L_pretrained_residual_cpu logger=csv    # 12 points
#   python src/report.py multirun/sensitivity_L_pretrained_residual_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_L_pretrained_residual_cpu.yaml
defaults:
  - override /trainability: pretrained_residual
sweep_name: sensitivity_L_pretrained_residual_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml), no bias at any step.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2                 # first: every value of seed 0 finishes before seed 1 starts
      latents.L: 1,2,3,4
