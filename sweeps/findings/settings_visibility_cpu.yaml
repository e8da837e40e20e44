# The paper's Table 1 visibility claim on the CPU grid (data.min_visibility 2: vis > 40 %), tested on sweeps/settings_visibility_cpu.yaml by
# `python src/report.py multirun/settings_visibility_cpu` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
findings:
  - above: ["2", "1"]                       # paper +3.5 (Setting 2: 38.9 vs 35.4)
