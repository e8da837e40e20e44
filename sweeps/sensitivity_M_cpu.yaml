# @package _global_
# CPU twin of Fig. 3 on SimScenes: sensitivity to the latent width M around the CPU demo model.
#   python src/train.py -m sweep=sensitivity_M_cpu             # 8 points, about 80 min on 2 cores
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/sensitivity_M_cpu.yaml
defaults:
  - override /trainability: azimuth_std   # the azimuth-bias CPU recipe this table was measured with
sweep_name: sensitivity_M_cpu
# Each point trains the CPU demo as `python src/train.py trainability=azimuth_std` does (same steps, full val and test
# splits), so every point compares step for step with that azimuth-bias run.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      latents.M: 32,64,128,256
      seed: 0,1
