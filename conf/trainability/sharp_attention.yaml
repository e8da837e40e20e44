# @package _global_
# Sharp attention from the first step, no azimuth bias: a learned scale of every logit of the input
# cross-attention (started at 16) and of the decoder cross-attention (started at 8). At the default
# init both attentions are near-uniform (entropy 99 % of the maximum), so every latent and every BEV
# cell start as the mean of all they see; scaled, each latent starts on its own part of the tokens
# and each BEV cell on a few latents (docs/trainability.md). Latents std 1.0.
latents: {init_std: 1.0, logit_scale: 16.0}
decoder: {logit_scale: 8.0}
