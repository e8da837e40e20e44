# CPU image encoder, chosen by measurement (benchmarks/bench_model.py): timm mobilenetv3_small_100
# cut after stride 16 (0.27 M parameters with the fusion convs), from scratch (no network here).
_target_: lara.model.image_encoder.ImageEncoder
name: mobilenetv3_small_100
pretrained: false
checkpoint: null
out_channels: 128
backbone_kwargs: null      # timm.create_model arguments (timm's defaults)
