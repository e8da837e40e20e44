# @package _global_
# Latents that compete for the image tokens (slot attention: softmax over the latents in the input
# cross-attention), latents std 1.0, no azimuth bias.
latents: {init_std: 1.0, compete: true}
