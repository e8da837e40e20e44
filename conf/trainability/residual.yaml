# @package _global_
# Only the residual decoder.
latents: {init_std: 0.02}
decoder: {residual: true}
azimuth_bias: {kappa: 0.0}
