# @package _global_
# CPU twin of Table 2 (left) + PETR on SimScenes with the CPU demo model.
#   python src/train.py -m sweep=input_embeddings_cpu             # 10 points, measured 1 h 53 min on 2 cores
#   python src/report.py multirun/input_embeddings_cpu
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/input_embeddings_cpu.yaml
defaults:
  - override /experiment: cpu_demo_v1   # the CPU demo these tables were measured with
sweep_name: input_embeddings_cpu
# Each point trains the CPU demo of `experiment=cpu_demo_v1` (full val and test splits) but for
# 2,500 steps instead of 3,000, so that 10 points fit in about 2 hours (10.5-12 min a point).
trainer:
  max_steps: 2500

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      input_emb: rays,rays_cam_idx_fourier,cam_idx_fourier,fourier,petr
      seed: 0,1
