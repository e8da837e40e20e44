# @package _global_
# The conventions with which the CPU tables in docs/results/ were measured (before
# docs/paper_fidelity.md's measurements): rays through pixel 8u + 3.5 of feature cell u, the
# official code's stride-16 resize (identical to the current one at 56 x 120 images), and the
# learned camera-index embedding and BEV query starting at std 0.02, the training shuffle drawn
# from torch's global RNG (data.shuffle). The sweeps of those tables
# select it, so their commands reproduce them.
encoder:
  pixel_offset: 3.5
  stride16_resize: stretch
learned_embedding_init_std: 0.02
data:
  shuffle: global_rng
