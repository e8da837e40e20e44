# @package _global_
# Azimuth bias + std 1.0 + residual decoder (the CPU demo default until the 3,000-step runs of the README).
latents: {init_std: 1.0}
decoder: {residual: true}
azimuth_bias: {kappa: 16.0}
