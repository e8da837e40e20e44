# @package _global_
# Hydra's default launcher: sweep points run one after another in this process.
#   python src/train.py -m latents.N=64,128
defaults:
  - override /hydra/launcher: basic
