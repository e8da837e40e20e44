# Table 2 row "cam idx + Fourier": a composition, not a new class.
_target_: lara.embeddings.input.CompositeEmbedding
parts: [cam_idx, fourier]
options:
  cam_idx:
    init_std: ${oc.select:learned_embedding_init_std,1.0}  # train.yaml: learned_embedding_init_std
  fourier: {num_bands: 25}
