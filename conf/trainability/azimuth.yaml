# @package _global_
# Only the azimuth attention bias (kappa 16).
azimuth_bias: {kappa: 16.0}
