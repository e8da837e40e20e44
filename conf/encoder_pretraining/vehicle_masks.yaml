# Pretraining of the image encoder on SimScenes per-camera vehicle masks (src/pretrain_encoder.py,
# lara.training.pretrain_encoder): a task with no BEV geometry and no calibration. Every key but
# cache_dir and log_every is part of the checkpoint's cache key.
task: vehicle_masks        # per pixel of each camera image: does it show a vehicle (renderer id buffer)
                           # | vehicle_masks_depth (and the log of its depth: encoder_pretraining=vehicle_masks_depth)
depth_weight: null         # vehicle_masks_depth: weight of the log-depth L1 loss beside the mask BCE (required there)
num_samples: 1000          # SimScenes train-split samples (x 6 cameras) to train on: indices 0..num_samples-1
eval_samples: 50           # the next train-split samples, for the mask IoU it reports (never val / test)
data_seed: 0               # the SimScenes seed (= data.seed of the BEV training)
image_size: [56, 120]      # [H, W] (= data.image_size of the CPU demo)
rig: nuscenes
steps: 1500
batch_size: 24             # camera images per step (= 4 samples x 6 cameras of the BEV training)
lr: 2.0e-3                 # AdamW, cosine to 0 at the last step
weight_decay: 1.0e-5
pos_weight: 2.0            # BCE weight of vehicle pixels
head_width: 32             # hidden channels of the per-pixel head (dropped after pretraining)
seed: 0
log_every: 100
cache_dir: ${oc.env:LARA_CACHE,${hydra:runtime.cwd}/.cache}/encoders
