# @package _global_
# Does it run end to end? One training and one validation batch (Lightning's fast_dev_run): no
# logger, no checkpoints, no test. Seconds on the CPU demo config:
#   python src/train.py debug=fast_dev_run [other overrides]
defaults:
  - override /logger: none

data:
  cache_dir: null          # SimScenes: render the few samples read on the fly, not the whole split first
trainer:
  fast_dev_run: true
