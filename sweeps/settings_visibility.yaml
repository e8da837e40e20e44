# @package _global_
# Paper Table 1 (LaRa rows), paper scale: nuScenes, Setting 1 / Setting 2, vis > 0 % / vis > 40 %.
# Each experiment bundle sets the data (nuScenes), the grid, the visibility rule and the paper recipe.
#   python src/train.py -m sweep=settings_visibility data.dataroot=/path/to/nuscenes launcher=slurm
#   python src/report.py multirun/settings_visibility
# Paper (nuScenes val): Setting 2 vis>0 35.4, Setting 1 vis>40 41.4, Setting 2 vis>40 38.9.
# Total batch 8: data.total_batch of the paper experiments, reached by gradient accumulation on any device count.
# The paper's claims this sweep tests (report.py prints their verdicts): sweeps/findings/settings_visibility.yaml
sweep_name: settings_visibility

hydra:
  sweep:
    dir: multirun/${sweep_name}    # stable: re-running the same command resumes the sweep
  sweeper:
    params:
      experiment: paper_setting2_vis0,paper_setting1_vis40,paper_setting2_vis40
      seed: 0,1,2
