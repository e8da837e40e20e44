# The paper's Fig. 3 claim on the latent width M (no clear trend: the ends within 2 points), tested on sweeps/sensitivity_M.yaml by
# `python src/report.py multirun/sensitivity_M` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
reference: "256"                            # the paper's M
findings:
  - equivalent: ["512", "128"]              # Fig. 3 (no numbers): no clear trend in M
    margin: 2.0
