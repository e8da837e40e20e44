# @package _global_
# Paper Table 1: nuScenes Setting 2 (100 m x 100 m at 0.5 m), vis > 40 %.
# Reported vehicle IoU: 38.9 (LaRa), 36.0 (CVT).
defaults:
  - paper_setting2_vis0

name: paper_setting2_vis40
data:
  min_visibility: 2
