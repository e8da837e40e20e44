# The paper's claims of Table 2 (left) + supplementary, tested on sweeps/input_embeddings_pretrained_residual_cpu.yaml by
# `python src/report.py multirun/input_embeddings_pretrained_residual_cpu` (paired by seed; reference row: rays, the grid's first).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
# The grid is the paper's four rows; plucker, petr and cam_idx run into the same dir (the sweep file's
# header) are reported as rows, paired with rays. The supplementary's PETR comparison is a claim here;
# plucker and cam_idx alone are not the paper's rows and have none.
findings:
  - above: [rays, fourier]                  # paper +4.9 (35.4 vs 30.5)
  - above: [rays, cam_idx_fourier]          # paper +3.1
  - above: [cam_idx_fourier, fourier]       # paper +1.8: the camera index helps Fourier coordinates
  - above: [rays, rays_cam_idx_fourier]     # paper +1.0: adding camera index + Fourier to rays does not help
  - above: [rays, petr]                     # paper +0.6 (35.4 vs 34.8, supplementary); petr is not in the grid: its runs are the header's extra points
