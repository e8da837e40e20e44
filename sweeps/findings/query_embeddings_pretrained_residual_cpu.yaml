# The paper's claims of Table 2 (right), tested on sweeps/query_embeddings_pretrained_residual_cpu.yaml by
# `python src/report.py multirun/query_embeddings_pretrained_residual_cpu` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
findings:
  - above: [coords_radial, learned]         # paper +13.6: geometric queries beat learned ones
  - above: [coords, fourier]                # paper +4.5
  - above: [fourier, learned]               # paper +8.8
  - equivalent: [coords_radial, coords]     # paper +0.3: the radial distance adds little
    margin: 2.0
