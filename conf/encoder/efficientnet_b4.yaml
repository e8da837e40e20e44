# Paper image encoder: EfficientNet-B4 cut after its stride-16 stage, fused to stride 8, c = 128.
# Offline machines: pretrained=true needs the hub; pass a local state dict instead with
# encoder.checkpoint=/path/to/efficientnet_b4.pth (a timm/torch state dict of efficientnet_b4).
_target_: lara.model.image_encoder.ImageEncoder
name: efficientnet_b4
pretrained: true
checkpoint: null
out_channels: 128
