# Picks the device: a GPU when there is one (bf16), else the CPU. Built by Hydra's instantiate
# (lara.training.build.build_trainer): every key here is a lightning.Trainer argument, and
# trainer._target_ may name a subclass of it.
_target_: lightning.Trainer
accelerator: auto
devices: 1
strategy: auto
precision: null            # null: bf16-mixed on GPU, 32 on CPU
sync_batchnorm: false
max_epochs: 100
max_steps: 3000           # the CPU demo: 11-13 min on 2 cores (paper experiments set epochs)
val_check_interval: null   # null: once per epoch
check_val_every_n_epoch: 1
limit_train_batches: null
limit_val_batches: null
limit_test_batches: null
num_sanity_val_steps: 0
log_every_n_steps: 20
gradient_clip_val: 1.0
fast_dev_run: false
enable_progress_bar: true
deterministic: false
