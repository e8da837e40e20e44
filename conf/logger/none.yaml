# No logger: the run writes metrics.json, checkpoints and the PNGs of bev_examples/ only.
_target_: null
