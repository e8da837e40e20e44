# @package _global_
# The CPU default (azimuth bias kappa 16, latents std 1.0) with the bias faded linearly to 0 over the
# first 2,000 of the 3,000 steps: the model ends with its camera geometry from the input embedding
# alone (sweep=azimuth_fade_cpu; docs/results/azimuth_fade_cpu.md).
latents: {init_std: 1.0}
azimuth_bias: {kappa: 16.0, fade_steps: 2000}
