# Simple-BEV (Harley et al., ICRA 2023), camera only: lara.model.simple_bev.SimpleBEV. A 3-D voxel grid
# over the BEV grid, each voxel centre projected into every camera and the image features sampled
# bilinearly there, averaged over the cameras that see it, the height folded into channels, a
# compressor and a ResNet-18 BEV decoder. Its settings are these keys (model.z_cells=8, ...); LaRa's
# (latents.*, decoder.*, input_emb, query) do not apply and are refused. Values here are the CPU
# twin's (narrower); experiment=simple_bev_setting2_vis0 sets the paper's.
_target_: lara.model.simple_bev.SimpleBEV
z_bounds: [-4.5, 5.5]      # voxel heights, ego z up (official code: y in [-4, 6] in CAM_FRONT's frame, 1.51 m up)
z_cells: 8                 # voxel layers (official code: Y = 8)
# The two widths set the CPU twin's cost (its voxel features are feature_channels x z_cells per cell):
# 8 and 32 give a train step about the CPU LaRa's; 32 and 64 cost about 3x it, 16 and 32 1.4x
# (python benchmarks/bench_model.py --model simple_bev --skip-paper-step model.feature_channels=...).
feature_channels: 8        # image features after the 1 x 1 conv (official code: latent_dim 128)
bev_channels: 32           # the compressor's output, the decoder's input (official code: 128)
decoder_width: 16          # ResNet-18 stage width of the BEV decoder (official code: 64)
