# @package _global_
# The conventions of this version (docs/paper_fidelity.md). The receptive-field centre of each
# encoder's feature cells (encoder.pixel_offset, measured 8u) and how the stride-16 map is read
# (encoder.stride16_resize: centres, at u / 2) are properties of an encoder and live in its file.
learned_embedding_init_std: 1.0  # N(0, std) start of the learned camera-index embedding and BEV query
                                 # (official code: torch.randn, std 1)
data:
  shuffle: epoch_seeded    # the training order of epoch e depends only on (seed, e) | global_rng (conventions=v1)
