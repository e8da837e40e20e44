# A stronger pretraining of the image encoder (src/pretrain_encoder.py encoder_pretraining=vehicle_masks_depth;
# a training run takes it with the same override): every sample of the BEV training set instead of
# the first 1,000, twice the steps, and the depth of each pixel (the renderer's exact depth, as its
# log, L1) as a second target beside the vehicle masks. Depth is a target of the pretraining only:
# the BEV model never sees it. Cached like vehicle_masks, under its own key.
defaults:
  - vehicle_masks
  - _self_

task: vehicle_masks_depth
depth_weight: 0.5
num_samples: 2000          # = data.num_train of the BEV training: every training sample
steps: 3000
