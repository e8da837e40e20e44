# @package _global_
# Azimuth bias + std 1.0 + residual decoder: the recipe of experiment=cpu_demo_v1.
latents: {init_std: 1.0}
decoder: {residual: true}
azimuth_bias: {kappa: 16.0}
