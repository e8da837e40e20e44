# The official code's image encoder: EfficientNet-B4 with the weights ported from the TensorFlow
# release and TF "same" padding (official code: efficientnet_pytorch 0.7.1,
# EfficientNet.from_pretrained("efficientnet-b4") with efficientnet-b4-6ed6700e.pth, the file that
# library serves among its AutoAugment weights; timm's port of the same TF checkpoint is the tag
# aa_in1k). Cut after its stride-16 stage, fused to stride 8, c = 128, as encoder=efficientnet_b4.
# Offline: encoder.checkpoint=/path/to/tf_efficientnet_b4.pth, a timm state dict of
# tf_efficientnet_b4.aa_in1k (docs/paper_fidelity.md says how to get it). The paper experiments use it;
# encoder=efficientnet_b4 (timm's own weights, symmetric padding) stays an option.
_target_: lara.model.image_encoder.ImageEncoder
name: tf_efficientnet_b4.aa_in1k
pretrained: true
checkpoint: null
out_channels: 128
backbone_kwargs:           # timm.create_model arguments (tf_ models already take bn eps 1e-3 and "same" padding)
  bn_momentum: 0.01        # PyTorch convention, = 1 - TF's 0.99 (official code; timm's default 0.1)
  drop_path_rate: 0.2      # stochastic depth, scaled by block index (official code: drop_connect_rate 0.2)
pixel_offset: 15.0         # feature cell u sees pixel 8u + this, its receptive-field centre: "same" padding pads
                           # right/bottom, +1 px per stride-2 layer at its input scale (measured: stride 8 at
                           # 8u + 7, stride 16 at 16k + 15, the fused map at 8u + 15.0; docs/paper_fidelity.md)
stride16_resize: centres   # centres: cell u reads the stride-16 map at u / 2 | stretch (official code)
