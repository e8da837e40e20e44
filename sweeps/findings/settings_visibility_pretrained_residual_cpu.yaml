# The paper's claims of Table 1's visibility axis (train on vehicles of visibility > 0 % or > 40 %), tested on sweeps/settings_visibility_pretrained_residual_cpu.yaml by
# `python src/report.py multirun/settings_visibility_pretrained_residual_cpu` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
findings:
  - above: ["2", "1"]                       # paper +3.5 (Setting 2: 38.9 vs 35.4)
