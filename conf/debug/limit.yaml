# @package _global_
# A short run through every stage: 2 epochs of 20 training batches, validation and test on
# 5 batches each, with the checkpoints and the logger of a real run.
#   python src/train.py debug=limit
data:
  cache_dir: null          # SimScenes: render the batches read on the fly, not the whole split first
trainer:
  limit_train_batches: 20
  limit_val_batches: 5
  limit_test_batches: 5
  max_epochs: 2
  max_steps: -1
  log_every_n_steps: 5
