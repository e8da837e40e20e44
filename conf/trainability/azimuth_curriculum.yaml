# @package _global_
# The azimuth bias as a curriculum: the CPU default (kappa 16, latents std 1.0) with the bias faded
# linearly to 0 over the first 1,000 steps; the rest of training and every evaluation of the final
# checkpoint run without it (its saved azimuth_bias_scale is 0).
latents: {init_std: 1.0}
azimuth_bias: {kappa: 16.0, fade_steps: 1000}
