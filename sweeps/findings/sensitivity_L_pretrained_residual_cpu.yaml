# The paper's claims of Fig. 3 (self-attention layers L), tested on sweeps/sensitivity_L_pretrained_residual_cpu.yaml by
# `python src/report.py multirun/sensitivity_L_pretrained_residual_cpu` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
reference: "2"                              # the CPU demo's L (conf/train.yaml)
findings:
  - equivalent: ["4", "1"]                  # Fig. 3 (no numbers): no clear trend in L
    margin: 2.0
