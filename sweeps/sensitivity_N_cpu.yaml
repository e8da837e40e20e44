# @package _global_
# CPU twin of Fig. 3 on SimScenes: sensitivity to the number of latents N around the CPU demo model
# (default N = 128).
#   python src/train.py -m sweep=sensitivity_N_cpu             # 6 points, about 80 min on 2 cores
#   python src/report.py multirun/sensitivity_N_cpu
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_N_cpu.yaml
defaults:
  - override /experiment: cpu_demo_v1   # the CPU demo these tables were measured with
sweep_name: sensitivity_N_cpu
# Each point trains the CPU demo of `experiment=cpu_demo_v1` (full val and test splits) but for
# 2,500 steps instead of 3,000, as input_embeddings_cpu does: its N = 128 points are the same
# config as that sweep's `rays` points. Three values of N (a quarter, one and two times the
# default) keep the sweep under 1.5 hours; a grid on the command line replaces this one:
#   python src/train.py -m sweep=sensitivity_N_cpu latents.N=16,32,64,128,256
# N = 256 steps take about 0.35 s here (N = 128: 0.27 s), so 2,500 of them need about 15 min.
trainer:
  max_steps: 2500

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      latents.N: 32,128,256
      seed: 0,1
