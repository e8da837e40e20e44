# Table 2 row "rays + cam idx + Fourier": a composition, not a new class. Each part is that option's
# own config (conf/input_emb/<name>.yaml) under `parts.<name>`, so `input_emb.parts.fourier.num_bands=10`
# changes one; the embeddings are concatenated along channels in this order.
defaults:
  - rays@parts.rays
  - cam_idx@parts.cam_idx
  - fourier@parts.fourier
  - _self_

_target_: lara.embeddings.input.CompositeEmbedding
