# @package _global_
# Train on one batch over and over (Lightning's overfit_batches: the same first training batch,
# unshuffled, and the first validation batch): train/loss should fall towards 0 within a few
# hundred steps; if it does not, the model, the loss or the labels are broken.
#   python src/train.py debug=overfit logger=csv
data:
  cache_dir: null          # SimScenes: render the batches read on the fly, not the whole split first
trainer:
  overfit_batches: 1
  max_epochs: 300          # one batch per epoch
  max_steps: 300
  check_val_every_n_epoch: 50
  log_every_n_steps: 10
run_test: false
