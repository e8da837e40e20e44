# @package _global_
# As the paper: latents N(0, 0.02), non-residual decoder, no azimuth bias: train.yaml's values, nothing to change.
