# @package _global_
# Paper Fig. 3, paper scale: sensitivity to the latent width M (nuScenes Setting 2, vis > 0 %).
#   python src/train.py -m sweep=sensitivity_M data.dataroot=/path/to/nuscenes launcher=slurm
# Paper: no clear trend in M. The figure gives no numbers; the values below span its range.
# Total batch 8: data.total_batch of the paper experiments, reached by gradient accumulation on any device count.
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_M.yaml
defaults:
  - override /experiment: paper_setting2_vis0   # the paper's recipe, Setting 2, vis > 0 %
sweep_name: sensitivity_M

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      latents.M: 128,256,512
      seed: 0,1,2
