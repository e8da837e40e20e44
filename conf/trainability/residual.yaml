# @package _global_
# Only the residual decoder.
decoder: {residual: true}
