# TensorBoard event files in <run dir>/tensorboard/ (needs `pip install tensorboard`):
#   tensorboard --logdir outputs/
# build_logger passes save_dir (the run dir).
_target_: lightning.pytorch.loggers.TensorBoardLogger
name: tensorboard
version: ""
