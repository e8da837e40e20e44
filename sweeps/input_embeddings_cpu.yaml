# @package _global_
# CPU twin of Table 2 (left) + PETR on SimScenes with the CPU demo model.
#   python src/train.py -m sweep=input_embeddings_cpu             # 10 points, about 110 min on 2 cores
#   python src/report.py multirun/input_embeddings_cpu
sweep_name: input_embeddings_cpu
max_minutes: 9                   # fit budget per point: 110 min / 10 points, minus start-up and test
trainer:
  limit_val_batches: 16

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      input_emb: rays,rays_cam_idx_fourier,cam_idx_fourier,fourier,petr
      seed: 0,1
