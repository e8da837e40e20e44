# @package _global_
# Paper Table 2 (right), paper scale: BEV query embedding, nuScenes Setting 2, vis > 0 %.
#   python src/train.py -m sweep=query_embeddings data.dataroot=/path/to/nuscenes launcher=slurm
# Paper: coords + radial 35.4; coords 35.1; Fourier 30.6; learned 21.8.
# Total batch 8: data.total_batch of the paper experiments, reached by gradient accumulation on any device count.
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/query_embeddings.yaml
defaults:
  - override /experiment: paper_setting2_vis0   # the paper's recipe, Setting 2, vis > 0 %
sweep_name: query_embeddings

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      query: coords_radial,coords,fourier,learned
      seed: 0,1,2
