# @package _global_
# CPU twin of Fig. 3 on SimScenes: sensitivity to the self-attention layers L around the CPU demo model.
#   python src/train.py -m sweep=sensitivity_L_cpu             # 8 points, about 80 min on 2 cores
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_L_cpu.yaml
defaults:
  - override /trainability: azimuth_std   # the azimuth-bias CPU recipe this table was measured with
sweep_name: sensitivity_L_cpu
# Each point trains the CPU demo as `python src/train.py trainability=azimuth_std` does (same steps, full val and test
# splits), so every point compares step for step with that azimuth-bias run.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      latents.L: 1,2,3,4
      seed: 0,1
