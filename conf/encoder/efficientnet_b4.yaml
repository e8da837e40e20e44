# Paper image encoder: EfficientNet-B4 cut after its stride-16 stage, fused to stride 8, c = 128.
# Offline machines: pretrained=true needs the hub; pass a local state dict instead with
# encoder.checkpoint=/path/to/efficientnet_b4.pth (a timm/torch state dict of efficientnet_b4).
_target_: lara.model.image_encoder.ImageEncoder
name: efficientnet_b4
pretrained: true
checkpoint: null
out_channels: 128
backbone_kwargs:           # timm.create_model arguments, as the official encoder (efficientnet_pytorch) has them
  bn_eps: 1.0e-3           # (official code: 1e-3; timm's default 1e-5)
  bn_momentum: 0.01        # PyTorch convention, = 1 - TF's 0.99 (official code; timm's default 0.1)
  drop_path_rate: 0.2      # stochastic depth, scaled by block index (official code: drop_connect_rate 0.2)
pixel_offset: 0.0          # feature cell u sees pixel 8u + this, its receptive-field centre (measured 8u:
                           # docs/paper_fidelity.md); 3.5 re-runs tables measured before the measurement
stride16_resize: centres   # centres: cell u reads the stride-16 map at u / 2 | stretch (official code:
                           # align_corners to the stride-8 size; identical at 56 x 120, off by up to 8 px at 224 x 480)
