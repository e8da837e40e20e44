# @package _global_
# Orthogonal latents (RMS entry 1.0) with a learned temperature per latent in the input
# cross-attention, no azimuth bias.
latents: {init_std: 1.0, init: orthogonal, temperature: true}
