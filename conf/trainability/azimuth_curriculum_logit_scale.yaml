# @package _global_
# The azimuth bias as a curriculum that the model can replace: the bias (kappa 16) fades linearly to 0
# over the first 2,000 of the 3,000 steps, while a learned scale of every logit of the input and of
# the decoder cross-attention (started at 1: the default model at init) lets the model sharpen its
# own attention as the bias goes. When the bias of azimuth_curriculum reaches 0 the attention falls
# back to near-uniform and IoU to 0 (docs/trainability.md). The last third of training and every
# evaluation of the final checkpoint run without the bias. Latents std 1.0.
latents: {init_std: 1.0, logit_scale: 1.0}
decoder: {logit_scale: 1.0}
azimuth_bias: {kappa: 16.0, fade_steps: 2000}
