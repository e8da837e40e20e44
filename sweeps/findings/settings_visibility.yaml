# The paper's Table 1 claims (LaRa rows), tested on sweeps/settings_visibility.yaml by
# `python src/report.py multirun/settings_visibility` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
findings:
  - above: [paper_setting2_vis40, paper_setting2_vis0]   # paper +3.5 (38.9 vs 35.4)
  - above: [paper_setting1_vis40, paper_setting2_vis40]  # paper +2.5 (41.4 vs 38.9)
