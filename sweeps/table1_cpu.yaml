# @package _global_
# CPU twin of Table 1 on SimScenes: LaRa and the three baselines under one label pipeline, one metric
# and one schedule (the CPU demo's with the azimuth-bias recipe: python src/train.py trainability=azimuth_std), each model its CPU twin (conf/model/).
#   python src/train.py -m sweep=table1_cpu                       # 12 points, 3 seeds
#   python src/report.py multirun/table1_cpu
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/table1_cpu.yaml
defaults:
  - override /trainability: azimuth_std   # the azimuth-bias CPU recipe this table was measured with
sweep_name: table1_cpu

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1,2          # seed first: every model's seed 0 is done before any seed 1
      model: lara,lift_splat,cvt,simple_bev
