# The paper's claims of Fig. 3 (latent width M), tested on sweeps/sensitivity_M_pretrained_residual_cpu.yaml by
# `python src/report.py multirun/sensitivity_M_pretrained_residual_cpu` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
reference: "128"                            # the CPU demo's M (conf/train.yaml)
findings:
  - equivalent: ["256", "32"]               # Fig. 3 (no numbers): no clear trend in M
    margin: 2.0
