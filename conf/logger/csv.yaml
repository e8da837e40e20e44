# metrics.csv in the run directory; no account needed. build_logger passes save_dir (the run dir).
_target_: lightning.pytorch.loggers.CSVLogger
name: ""
version: ""
