# Weights & Biases, offline by default: `wandb sync <run dir>/wandb/offline-run-*` uploads later.
# Go online with logger.mode=online (after `wandb login`). build_logger passes save_dir (the run
# dir), the run's name, group (the sweep) and tags (these plus the ablation choices).
_target_: lightning.pytorch.loggers.WandbLogger
project: lara-lab
entity: null
mode: offline
log_model: false
tags: []
