# @package _global_
# Paper Fig. 3, paper scale: sensitivity to the number of latents N (nuScenes Setting 2, vis > 0 %).
#   python src/train.py -m sweep=sensitivity_N data.dataroot=/path/to/nuscenes launcher=slurm
# Paper: IoU rises with N; N=512 needs 32 GB GPUs. The figure gives no numbers; the values below span its range.
# Total batch 8: data.total_batch of the paper experiments, reached by gradient accumulation on any device count.
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_N.yaml
defaults:
  - override /experiment: paper_setting2_vis0   # the paper's recipe, Setting 2, vis > 0 %
sweep_name: sensitivity_N

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      latents.N: 64,128,256,512
      seed: 0,1,2
