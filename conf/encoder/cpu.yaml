# CPU image encoder, chosen by measurement (benchmarks/bench_model.py): timm mobilenetv3_small_100
# cut after stride 16 (0.27 M parameters with the fusion convs), from scratch (no network here).
_target_: lara.model.image_encoder.ImageEncoder
name: mobilenetv3_small_100
pretrained: false
checkpoint: null
out_channels: 128
backbone_kwargs: null      # timm.create_model arguments (timm's defaults)
pixel_offset: 0.0          # feature cell u sees pixel 8u + this, its receptive-field centre (measured 8u:
                           # docs/paper_fidelity.md); 3.5 re-runs tables measured before the measurement
stride16_resize: centres   # centres: cell u reads the stride-16 map at u / 2 | stretch (official code:
                           # align_corners to the stride-8 size; identical at 56 x 120, off by up to 8 px at 224 x 480)
