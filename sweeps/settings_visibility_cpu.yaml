# @package _global_
# CPU twin of Table 1 on SimScenes: the visibility rule (vis > 0 % vs > 40 %) on the CPU grid.
# The paper's Setting 1 / 2 grids (400 x 200, 200 x 200 cells) are out of a CPU budget, so only the
# visibility axis is reproduced here; the paper column shows the Setting 2 numbers.
#   python src/train.py -m sweep=settings_visibility_cpu          # 4 points, about 45 min on 2 cores
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/settings_visibility_cpu.yaml
defaults:
  - override /trainability: azimuth_std   # the azimuth-bias CPU recipe this table was measured with
sweep_name: settings_visibility_cpu
# Each point trains the CPU demo as `python src/train.py trainability=azimuth_std` does (same steps, full val and test
# splits), so every point compares step for step with that azimuth-bias run.

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      data.min_visibility: 1,2
      seed: 0,1
