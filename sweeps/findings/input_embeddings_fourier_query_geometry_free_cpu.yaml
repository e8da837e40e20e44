# The paper's claims of Table 2 (left) among this sweep's rows (rays, cam_idx_fourier, fourier), tested
# on sweeps/input_embeddings_fourier_query_geometry_free_cpu.yaml by `python src/report.py multirun/input_embeddings_fourier_query_geometry_free_cpu`
# (paired by seed; reference row: rays). The paper's numbers are with coordinate queries, ours with Fourier ones.
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
findings:
  - above: [rays, fourier]                  # paper +4.9
  - above: [rays, cam_idx_fourier]          # paper +3.1
  - above: [cam_idx_fourier, fourier]       # paper +1.8
