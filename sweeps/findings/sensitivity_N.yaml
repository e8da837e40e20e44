# The paper's Fig. 3 claim on the number of latents N, tested on sweeps/sensitivity_N.yaml by
# `python src/report.py multirun/sensitivity_N` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
reference: "256"                            # the paper's N
findings:
  - rising: latents.N                       # Fig. 3 (no numbers): IoU rises with N from 64 to 512
