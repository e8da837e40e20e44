# BEV query: Fourier features of the normalised coordinates (Table 2), 2 * (1 + 2 * num_bands) ch.
_target_: lara.embeddings.query.FourierQuery
num_bands: 16
max_freq: null  # null: each axis's Nyquist frequency (grid size / 2)
