# @package _global_
# Only the azimuth attention bias (kappa 16).
latents: {init_std: 0.02}
decoder: {residual: false}
azimuth_bias: {kappa: 16.0}
