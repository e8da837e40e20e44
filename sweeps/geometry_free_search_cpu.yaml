# @package _global_
# Screening of the geometry-free CPU recipes (docs/trainability.md, "Geometry-free candidates"):
# recipes in which, at evaluation, a model's only geometry comes through its input and query
# embeddings. Each candidate x input_emb (rays: camera geometry; fourier: pixel position only,
# blind to the calibration) x 2 seeds, at the CPU demo's 3,000 steps with no wall-clock cap.
#   python src/pretrain_encoder.py                                          # once, a few minutes (cached)
#   python src/train.py -m sweep=geometry_free_search_cpu logger=csv        # 24 points, about 5.5 h on 2 cores (12-14 min each)
#   python src/report.py multirun/geometry_free_search_cpu                  # table and curves.png (IoU, prob. gap vs step)
# A recipe that lets the model learn and puts rays above fourier is the one to re-measure with 3 seeds.
# Read azimuth_curriculum on its validations after step 1,000 (the fade's end): its best validation
# may be an earlier one, made while the bias was still on. No test split here (run_test: false).
sweep_name: geometry_free_search_cpu
max_minutes: null                 # no cap: every point trains its full schedule
run_test: false

hydra:
  sweep:
    dir: multirun/${sweep_name}
  sweeper:
    params:
      seed: 0,1                   # first: every recipe of seed 0 finishes before seed 1 starts
      trainability: azimuth_curriculum,latent_competition,orthogonal_temperature,pretrained_encoder,sharp_attention,azimuth_curriculum_logit_scale
      input_emb: rays,fourier
