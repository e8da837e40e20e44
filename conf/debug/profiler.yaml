# @package _global_
# Where a training step spends its time: Lightning's simple profiler over 20 steps (data loading,
# forward + backward, optimiser), printed when fit ends. SimScenes samples are rendered on the
# fly here, so data loading includes rendering; add data.cache_dir=<dir> to profile cached data.
#   python src/train.py debug=profiler
data:
  cache_dir: null
trainer:
  profiler: simple
  max_steps: 20
  limit_val_batches: 5
  limit_test_batches: 5
run_test: false
