# @package _global_
# CPU twin of Table 2 (left) + PETR with the geometry-free CPU recipe (trainability=pretrained_encoder,
# docs/trainability.md): at evaluation no bias or prior carries calibration, so the only camera
# geometry a model has comes through its input embedding. The azimuth-bias twin is input_embeddings_cpu.
#   python src/pretrain_encoder.py      # once: the recipe's pretrained encoder, about 2 min (cached)
#   python src/train.py -m sweep=input_embeddings_geometry_free_cpu logger=csv    # 15 points, about 2 h 35 min on 2 cores (measured: 10 min a point, two at a time)
#   python src/report.py multirun/input_embeddings_geometry_free_cpu --docs docs/results
#   python src/rig_transfer.py sweep_dir=multirun/input_embeddings_geometry_free_cpu docs_dir=docs/results
#   python src/attention.py sweep_dir=multirun/input_embeddings_geometry_free_cpu docs_dir=docs/results   # MSE on overlaps
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/input_embeddings_geometry_free_cpu.yaml
defaults:
  - override /trainability: pretrained_encoder
sweep_name: input_embeddings_geometry_free_cpu
# The CPU demo's 3,000 steps (trainer/default.yaml), no bias at any step.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2                 # first: every embedding of seed 0 finishes before seed 1 starts
      input_emb: rays,rays_cam_idx_fourier,cam_idx_fourier,fourier,petr
