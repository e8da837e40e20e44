# @package _global_
# Paper Table 2 (left) + the supplementary PETR row, paper scale: nuScenes Setting 2, vis > 0 %.
#   python src/train.py -m sweep=input_embeddings data.dataroot=/path/to/nuscenes launcher=slurm
#   python src/report.py multirun/input_embeddings
# Paper: rays 35.4; rays + cam idx + Fourier 34.4; cam idx + Fourier 32.3; Fourier 30.5; PETR 34.8.
# Total batch 8: data.total_batch of the paper experiments, reached by gradient accumulation on any device count.
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/input_embeddings.yaml
defaults:
  - override /experiment: paper_setting2_vis0   # the paper's recipe, Setting 2, vis > 0 %
sweep_name: input_embeddings

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      input_emb: rays,rays_cam_idx_fourier,cam_idx_fourier,fourier,petr
      seed: 0,1,2
