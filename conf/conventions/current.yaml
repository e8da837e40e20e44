# @package _global_
# The conventions of this version (docs/paper_fidelity.md): rays through the measured
# receptive-field centre 8u of feature cell u, the stride-16 map read at u / 2, learned
# embeddings starting at std 1 (official code), the training order of each epoch seeded by
# (seed, epoch). Nothing to override.
