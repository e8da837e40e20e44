# The LaRa nn.Module (lara.model.lara.LaRa). lara.training.build.build_model instantiates it with
# the encoder, the input and query embeddings (their own groups) and the data's grid, task count,
# camera count and image size. Each argument points at the key a user sets: set those
# (latents.N=64, decoder.heads=8, azimuth_bias.kappa=0, ...), not these.
_target_: lara.model.lara.LaRa
embed_dim: ${embed_dim}
num_latents: ${latents.N}
latent_dim: ${latents.M}
num_layers: ${latents.L}
cross_heads: ${latents.cross_heads}
self_heads: ${latents.self_heads}
decoder_heads: ${decoder.heads}
mlp_ratio: ${latents.mlp_ratio}
latent_init_std: ${latents.init_std}
residual_decoder: ${decoder.residual}
query_dim: ${decoder.query_dim}
query_downsample: ${decoder.query_downsample}
bev_cnn_width: ${decoder.bev_cnn_width}
output_prior: ${oc.select:decoder.output_prior,null}
azimuth_bias_kappa: ${azimuth_bias.kappa}
azimuth_bias_learned: ${azimuth_bias.learned}
# Geometry-free symmetry breaking (docs/trainability.md); configs saved before these keys existed
# build with them off.
latent_init: ${oc.select:latents.init,normal}
latent_competition: ${oc.select:latents.compete,false}
latent_temperature: ${oc.select:latents.temperature,false}
input_logit_scale: ${oc.select:latents.logit_scale,null}
decoder_logit_scale: ${oc.select:decoder.logit_scale,null}
