# Fourier features of per-camera feature coordinates (Table 2 "Fourier"): 2 * (1 + 2 * num_bands) ch.
_target_: lara.embeddings.input.FourierEmbedding
num_bands: 25
max_freq: null  # null: each axis's Nyquist frequency (feature size / 2)
