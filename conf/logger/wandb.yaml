# Weights & Biases, offline by default: `wandb sync <run dir>/wandb/offline-run-*` uploads later.
# Go online with logger.mode=online (after `wandb login`).
kind: wandb
project: lara-lab
entity: null
mode: offline
log_model: false
tags: []
