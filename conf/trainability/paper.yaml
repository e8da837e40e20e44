# @package _global_
# As the paper: latents N(0, 0.02), non-residual decoder, no azimuth bias.
latents: {init_std: 0.02}
decoder: {residual: false}
azimuth_bias: {kappa: 0.0}
