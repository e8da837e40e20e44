# @package _global_
# Paper Table 1: nuScenes Setting 1 (100 m x 50 m at 0.25 m, CVT's), vis > 40 %: token-1 boxes
# dropped from the target as LaRa does (val/iou_vis40 reports CVT's ignore rule beside it).
# Reported vehicle IoU: 41.4 (LaRa), 37.5 (CVT).
defaults:
  - paper_setting2_vis0
  - override /grid: setting1

name: paper_setting1_vis40
data:
  min_visibility: 2
metrics:
  distance_bands: [[0, 20], [20, 35], [35, 56]]
