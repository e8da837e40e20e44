# The paper's claims of Fig. 3 (number of latents N), tested on sweeps/sensitivity_N_pretrained_residual_cpu.yaml by
# `python src/report.py multirun/sensitivity_N_pretrained_residual_cpu` (paired by seed).
# Not a Hydra config: a claim in the sweep file would enter every run's config, and resume trains a
# finished point again when its config changes. Forms and verdicts: docs/sweeps.md, "Findings".
reference: "128"                            # the CPU demo's N (conf/train.yaml)
findings:
  - rising: latents.N                       # Fig. 3 (no numbers): IoU rises with N from 64 to 512
