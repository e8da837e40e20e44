# @package _global_
# Only the latent init scale: std 1.0.
latents: {init_std: 1.0}
