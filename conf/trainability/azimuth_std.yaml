# @package _global_
# Azimuth bias + latent init std 1.0, non-residual decoder: the CPU demo default.
latents: {init_std: 1.0}
azimuth_bias: {kappa: 16.0}
