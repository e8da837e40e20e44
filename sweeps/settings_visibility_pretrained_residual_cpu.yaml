# @package _global_
# CPU twin of Table 1's visibility axis (train on vehicles of visibility > 0 % or > 40 %) with the geometry-free CPU recipe whose seeds agree
# (trainability=pretrained_residual: the pretrained encoder, the residual decoder, AdamW 1e-3;
# docs/trainability.md). The paper's Setting 1 / 2 grids are out of a CPU budget: only the visibility rule is reproduced (the paper column shows its Setting 2 numbers).
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 3 min (cached)
#   python src/train.py -m sweep=settings_visibility_pretrained_residual_cpu logger=csv    # 6 points
#   python src/report.py multirun/settings_visibility_pretrained_residual_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/settings_visibility_pretrained_residual_cpu.yaml
defaults:
  - override /trainability: pretrained_residual
sweep_name: settings_visibility_pretrained_residual_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml), no bias at any step.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2                 # first: every value of seed 0 finishes before seed 1 starts
      data.min_visibility: 1,2
