# @package _global_
# Rays against pixel Fourier features when the azimuth prior is gone by the end of training: the
# azimuth bias gets learning started, then fades linearly to 0 over the first 2,000 of the 3,000
# steps, so the trained model takes its camera geometry from the input embedding alone. Evaluate
# the runs on changed rigs with src/rig_transfer.py (docs/results/rig_transfer.md).
#   python src/train.py -m sweep=azimuth_fade_cpu logger=csv        # 4 points, about 50 min on 2 cores
#   python src/rig_transfer.py sweep_dir=multirun/azimuth_fade_cpu
defaults:
  - override /conventions: v1   # the conventions its table in docs/results/ was measured with
  - override /trainability: azimuth_fade
sweep_name: azimuth_fade_cpu

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1                   # first: both embeddings of seed 0 finish before seed 1 starts
      input_emb: rays,fourier
