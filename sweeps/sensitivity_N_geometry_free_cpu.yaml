# @package _global_
# CPU twin of Fig. 3 (number of latents N) with the geometry-free CPU recipe
# (trainability=pretrained_encoder, docs/trainability.md), around the CPU demo's N = 128. The
# azimuth-bias twin is sensitivity_N_cpu. N = 256 steps cost about 1.3x those of N = 128.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 2 min (cached)
#   python src/train.py -m sweep=sensitivity_N_geometry_free_cpu logger=csv    # 9 points, about 2 h on 2 cores, two at a time (measured: 189 min of point time)
#   python src/report.py multirun/sensitivity_N_geometry_free_cpu --docs docs/results
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_N_geometry_free_cpu.yaml
defaults:
  - override /trainability: pretrained_encoder
sweep_name: sensitivity_N_geometry_free_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml).

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2
      latents.N: 32,128,256
