# @package _global_
# CPU twin of Table 2 (left) + PETR on SimScenes with the CPU demo model.
#   python src/train.py -m sweep=input_embeddings_cpu             # 10 points, about 100 min on 2 cores
#   python src/report.py multirun/input_embeddings_cpu
sweep_name: input_embeddings_cpu
# Each point trains the CPU demo as `python src/train.py` does (full val and test splits) but for
# 2,500 steps instead of 3,000, so that 10 points fit in about 2 hours; max_minutes is only a
# safety cap (120 min / points) for a slow machine: a capped point shows in the report's steps.
# (11 min capped the first `rays` point at step 2,343 on a busy day: 2,500 steps took 9.5-11 min.)
max_minutes: 12
trainer:
  max_steps: 2500

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      input_emb: rays,rays_cam_idx_fourier,cam_idx_fourier,fourier,petr
      seed: 0,1
