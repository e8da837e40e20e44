# The paper's Fig. 3 claim on the self-attention layers L (no clear trend: the ends within 2 points), tested on sweeps/sensitivity_L.yaml by
# `python src/report.py multirun/sensitivity_L` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
reference: "4"                              # the paper's L
findings:
  - equivalent: ["8", "2"]                  # Fig. 3 (no numbers): no clear trend in L
    margin: 2.0
