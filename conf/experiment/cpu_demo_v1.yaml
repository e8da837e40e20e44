# @package _global_
# The CPU demo with which the tables in docs/results/{input_embeddings,query_embeddings,
# sensitivity_N}_cpu.md were measured: the default CPU demo with trainability=all (azimuth bias
# kappa 16, latents N(0, 1), residual decoder cross-attention) and the conventions of that
# code (conventions=v1). The sweeps of those tables use it, so their commands reproduce them. A
# trainability= choice on the command line replaces the trainability part.
defaults:
  - override /trainability: all
  - override /conventions: v1
