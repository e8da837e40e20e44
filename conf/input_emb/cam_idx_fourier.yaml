# Table 2 row "cam idx + Fourier": a composition, not a new class.
_target_: lara.embeddings.input.CompositeEmbedding
parts: [cam_idx, fourier]
options:
  cam_idx: {init_std: 1.0}   # (official code: torch.randn, std 1)
  fourier: {num_bands: 25}
