# @package _global_
# Parallel sweep points on one machine (hydra-joblib-launcher; one process per point).
#   python src/train.py -m launcher=joblib hydra.launcher.n_jobs=2 sweep=query_embeddings_cpu
# Each point's torch uses every core by default: split them, e.g. OMP_NUM_THREADS=<cores / n_jobs>.
defaults:
  - override /hydra/launcher: joblib

hydra:
  launcher:
    n_jobs: 2                    # points running at once
    backend: loky                # separate processes: a crashing point cannot take the others down
    prefer: processes
