"""The LaRa model: attention against a naive reference, encoder, BEV CNN, full forward, errors."""

import time

import pytest
import timm
import torch
import torch.nn.functional as F

from helpers import conv_layouts
from lara.embeddings.input import CameraIndexEmbedding, RayEmbedding
from lara.embeddings.query import CoordsRadialQuery
from lara.geometry import BevGrid, camera_rotation, rigid_transform
from lara.model.attention_layers import CrossAttentionBlock, MultiHeadAttention
from lara.model.bev_cnn import BevDecoderCNN
from lara.model.image_encoder import ImageEncoder
from lara.model.lara import LaRa

# The smallest timm backbone with stride-8 and stride-16 maps: keeps these tests fast.
TINY_ENCODER = "mobilenetv3_small_050"


def rig(batch: int, cameras: int, height: int, width: int):
    k = torch.tensor([[width / 2.0, 0.0, (width - 1) / 2], [0.0, width / 2.0, (height - 1) / 2], [0.0, 0.0, 1.0]])
    poses = [
        torch.tensor(rigid_transform(camera_rotation(360.0 * c / cameras), (1.0, 0.0, 1.5)), dtype=torch.float32)
        for c in range(cameras)
    ]
    return k.expand(batch, cameras, 3, 3).clone(), torch.stack(poses).expand(batch, -1, -1, -1).clone()


def tiny_lara(grid=BevGrid(-10, 10, -15, 15, 1.0), query_downsample=2, cameras=3, image_size=(32, 64), **kw):
    x, y = grid.shape
    options = dict(
        encoder=ImageEncoder(name=TINY_ENCODER, out_channels=16),
        input_embedding=RayEmbedding(num_cameras=cameras),
        query_embedding=CoordsRadialQuery(grid_shape=(x // query_downsample, y // query_downsample)),
        grid=grid,
        num_outputs=2,
        embed_dim=16,
        num_latents=8,
        latent_dim=32,
        num_layers=2,
        cross_heads=4,
        self_heads=2,
        decoder_heads=2,
        query_dim=16,
        query_downsample=query_downsample,
        bev_cnn_width=8,
        num_cameras=cameras,
        image_size=image_size,
    )
    options.update(kw)
    return LaRa(**options)


def batch(b=2, cameras=3, height=32, width=64, seed=0):
    torch.manual_seed(seed)
    return (torch.randn(b, cameras, 3, height, width), *rig(b, cameras, height, width))


# ----------------------------------------------------------------------------- attention


def naive_attention(attn: MultiHeadAttention, x, context, bias=None):
    """softmax(Q K^T / sqrt(d_head) + bias) V per head, written out with plain matmuls."""
    heads = attn.heads
    q, k, v = attn.to_q(x), attn.to_k(context), attn.to_v(context)
    dh = q.shape[-1] // heads
    outs = []
    for head in range(heads):
        sl = slice(head * dh, (head + 1) * dh)
        logits = q[..., sl] @ k[..., sl].transpose(-1, -2) / dh**0.5
        if bias is not None:
            logits = logits + bias[:, head] if bias.shape[1] > 1 else logits + bias[:, 0]
        outs.append(torch.softmax(logits, dim=-1) @ v[..., sl])
    return attn.to_out(torch.cat(outs, dim=-1))


@pytest.mark.parametrize("with_bias", [False, True])
def test_sdpa_attention_matches_a_naive_softmax(with_bias):
    torch.manual_seed(0)
    attn = MultiHeadAttention(query_dim=12, context_dim=20, heads=3)
    x, context = torch.randn(2, 5, 12), torch.randn(2, 9, 20)
    bias = 3.0 * torch.randn(2, 1, 5, 9) if with_bias else None  # one bias shared by the heads
    expected = naive_attention(attn, x, context, bias)
    torch.testing.assert_close(attn(x, context, bias), expected, atol=1e-5, rtol=1e-5)
    out, weights = attn(x, context, bias, return_attention=True)
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=1e-5)
    assert weights.shape == (2, 3, 5, 9)
    torch.testing.assert_close(weights.sum(-1), torch.ones(2, 3, 5))


def test_the_decoder_cross_attention_is_not_residual():
    # LayerNorm removes the query's scale: without the residual the output cannot see it.
    torch.manual_seed(0)
    queries, latents = torch.randn(1, 6, 8), torch.randn(1, 4, 16)
    plain = CrossAttentionBlock(query_dim=8, context_dim=16, heads=2, residual=False)
    torch.testing.assert_close(plain(queries, latents), plain(5.0 * queries, latents), atol=1e-5, rtol=1e-5)
    residual = CrossAttentionBlock(query_dim=8, context_dim=16, heads=2, residual=True)
    assert not torch.allclose(residual(queries, latents), residual(5.0 * queries, latents), atol=1e-3)


def test_a_head_count_that_does_not_divide_the_width_names_the_argument():
    # The model names its own arguments; build_model names the config keys (tests/test_hydra_model.py).
    with pytest.raises(ValueError, match="^cross_heads=32 does not divide latent_dim=100"):
        tiny_lara(latent_dim=100, cross_heads=32)
    with pytest.raises(ValueError, match="^decoder_heads=3 does not divide query_dim=16"):
        tiny_lara(decoder_heads=3)


# ----------------------------------------------------------------------------- image encoder


def test_encoder_is_stride_8_on_a_height_not_divisible_by_16():
    encoder = ImageEncoder(name=TINY_ENCODER, out_channels=24)
    # 56 x 120: the stride-16 map is 4 x 8, which x2 would give 8 x 16, not the 7 x 15 stride-8 map.
    out = encoder(torch.randn(2, 3, 56, 120))
    assert (encoder.stride, encoder.out_channels) == (8, 24)
    assert out.shape == (2, 24, 7, 15)


def test_encoder_strides_16_32_fuse_to_a_stride_16_map_and_unfused_gives_both_maps():
    # Lift-Splat's camera encoder fuses strides 16 and 32; CVT reads two unfused scales.
    lss = ImageEncoder(name=TINY_ENCODER, out_channels=20, strides=(16, 32))
    assert lss.stride == 16 and lss(torch.randn(1, 3, 64, 128)).shape == (1, 20, 4, 8)
    two = ImageEncoder(name=TINY_ENCODER, fuse=False)
    fine, coarse = two(torch.randn(1, 3, 64, 128))
    assert two.stride == 8 and (fine.shape[1], coarse.shape[1]) == two.channels
    assert fine.shape[-2:] == (8, 16) and coarse.shape[-2:] == (4, 8)
    assert two.fuse is None and two.out_channels is None
    with pytest.raises(ValueError, match=r"encoder.strides=\[8, 32\]"):
        ImageEncoder(name=TINY_ENCODER, strides=(8, 32))


def test_encoder_taps_give_the_named_modules_outputs_with_one_offset_per_map():
    # CVT's official layers are the first block of two stages, not stage ends: taps name them.
    enc = ImageEncoder(name=TINY_ENCODER, fuse=False, taps=["blocks.1.0", "blocks.3.0"], strides=[8, 16],
                       pixel_offset=[1.0, 3.0])
    fine, coarse = enc(torch.randn(1, 3, 64, 128))
    assert fine.shape[-2:] == (8, 16) and coarse.shape[-2:] == (4, 8) and enc.pixel_offsets == (1.0, 3.0)
    full = timm.create_model(TINY_ENCODER)
    assert sum(p.numel() for p in enc.parameters()) < sum(p.numel() for p in full.parameters())  # the rest is cut
    with pytest.raises(ValueError, match=r"give strides \[8, 16\], not encoder.strides=\[4, 16\]"):
        ImageEncoder(name=TINY_ENCODER, fuse=False, taps=["blocks.1.0", "blocks.3.0"], strides=[4, 16])
    with pytest.raises(ValueError, match=r"has no module 'blocks.9.0'"):
        ImageEncoder(name=TINY_ENCODER, fuse=False, taps=["blocks.1.0", "blocks.9.0"], strides=[8, 16])
    with pytest.raises(ValueError, match="only with encoder.fuse=false"):
        ImageEncoder(name=TINY_ENCODER, taps=["blocks.1.0", "blocks.3.0"], strides=[8, 16])


def test_a_pixel_offset_the_encoder_does_not_have_is_refused():
    # The check runs before timm builds anything: refused in milliseconds.
    with pytest.raises(ValueError, match=r"encoder.pixel_offset=0: .* 8u \+ 15 .*set encoder.pixel_offset=15"):
        ImageEncoder("tf_efficientnet_b4.aa_in1k", pixel_offset=0.0)
    with pytest.raises(ValueError, match=r"encoder.pixel_offset=3.5: .*mobilenetv3_small_100.* 8u \+ 0"):
        ImageEncoder("mobilenetv3_small_100", pixel_offset=3.5)
    # conventions=v1 keeps 3.5 with the stretched resize on purpose; an encoder not measured is not checked
    assert ImageEncoder("mobilenetv3_small_100", pixel_offset=3.5, stride16_resize="stretch").pixel_offset == 3.5
    assert ImageEncoder(TINY_ENCODER, pixel_offset=2.0).pixel_offset == 2.0


def test_encoder_is_cut_after_the_stride_16_stage():
    full = timm.create_model(TINY_ENCODER)
    encoder = ImageEncoder(name=TINY_ENCODER, out_channels=16)
    backbone = sum(p.numel() for p in encoder.backbone.parameters())
    assert backbone < 0.5 * sum(p.numel() for p in full.parameters())


def test_pretrained_without_network_fails_fast_and_says_how_to_pass_a_checkpoint(monkeypatch):
    # A closed local port stands for "no internet", whatever the machine running the tests has.
    monkeypatch.setenv("HF_ENDPOINT", "http://127.0.0.1:9")
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    start = time.monotonic()
    with pytest.raises(RuntimeError, match=r"encoder.checkpoint=/path/to/weights"):
        ImageEncoder(name=TINY_ENCODER, pretrained=True)
    assert time.monotonic() - start < 10.0


def test_a_local_checkpoint_loads_the_backbone_weights(tmp_path):
    source = timm.create_model(TINY_ENCODER)
    path = tmp_path / "weights.pth"
    torch.save({"state_dict": source.state_dict()}, path)
    encoder = ImageEncoder(name=TINY_ENCODER, pretrained=True, checkpoint=str(path))  # no network used
    loaded = encoder.backbone.state_dict()
    assert len(loaded) > 10
    for key, value in loaded.items():
        torch.testing.assert_close(value, source.state_dict()[key])


def test_a_missing_or_corrupt_checkpoint_names_the_file(tmp_path):
    missing = tmp_path / "nope.pth"
    with pytest.raises(FileNotFoundError, match="nope.pth"):
        ImageEncoder(name=TINY_ENCODER, checkpoint=str(missing))
    corrupt = tmp_path / "corrupt.pth"
    corrupt.write_bytes(b"not a torch file")
    with pytest.raises(RuntimeError, match="corrupt.pth"):
        ImageEncoder(name=TINY_ENCODER, checkpoint=str(corrupt))
    other = tmp_path / "other.pth"
    torch.save(timm.create_model("resnet18").state_dict(), other)
    with pytest.raises(RuntimeError, match="other.pth.*lacks"):
        ImageEncoder(name=TINY_ENCODER, checkpoint=str(other))


# ----------------------------------------------------------------------------- BEV CNN


@pytest.mark.parametrize("size", [(32, 32), (37, 50), (25, 9)])
def test_bev_cnn_returns_the_input_grid_size(size):
    cnn = BevDecoderCNN(in_channels=16, num_outputs=3, width=8)
    assert cnn(torch.randn(2, 16, *size)).shape == (2, 3, *size)


def test_bev_cnn_default_is_lift_splat_resnet18():
    cnn = BevDecoderCNN()
    resnet = timm.create_model("resnet18")
    for name in ("layer1", "layer2", "layer3"):
        ours = [tuple(p.shape) for p in getattr(cnn, name).parameters()]
        assert ours == [tuple(p.shape) for p in getattr(resnet, name).parameters()]
    assert cnn.stem[0].in_channels == 256 and cnn.head[-1].out_channels == 1


def test_the_bev_cnn_runs_nchw_on_the_cpu_from_width_64_and_nhwc_below():
    wide, narrow = BevDecoderCNN(in_channels=16, width=64), BevDecoderCNN(in_channels=16, width=16)
    assert conv_layouts(wide) == {"nchw"} and conv_layouts(narrow) == {"nhwc"}
    # Inside LaRa and Lift-Splat too: their encoders go NHWC, their BEV CNNs keep the choice.
    model = tiny_lara(bev_cnn_width=64)
    assert conv_layouts(model.bev_cnn) == {"nchw"} and conv_layouts(model.encoder) == {"nhwc"}
    assert conv_layouts(tiny_lara(bev_cnn_width=8).bev_cnn) == {"nhwc"}


def test_the_bev_cnn_gives_the_same_logits_and_gradients_in_either_layout():
    torch.manual_seed(0)
    cnn = BevDecoderCNN(in_channels=16, num_outputs=2, width=64).eval()  # eval: BN statistics do not move
    other = BevDecoderCNN(in_channels=16, num_outputs=2, width=64).eval()
    other.load_state_dict(cnn.state_dict())
    other.channels_last_on_cpu = True
    other.to(memory_format=torch.channels_last)
    assert conv_layouts(other) == {"nhwc"}
    x = torch.randn(2, 16, 24, 20)
    outs = []
    for module in (cnn, other):
        out = module(x)
        out.square().sum().backward()
        outs.append((out, module.stem[0].weight.grad))
    torch.testing.assert_close(outs[0][0], outs[1][0], rtol=1e-4, atol=1e-5)
    # The weight gradient sums over every cell in another order: equal up to float32 rounding, measured
    # against the gradient's norm (single elements near 0 differ by more, relatively).
    (grad, other_grad) = outs[0][1], outs[1][1]
    assert (grad - other_grad).norm() <= 1e-5 * grad.norm()


def test_the_nchw_bev_cnn_converts_a_channels_last_input_after_its_stem_not_before():
    """LaRa's decoder hands the BEV CNN a channels-last map; at width 64 on the CPU the stem reads it as
    it comes and only its 16x smaller output is converted to NCHW (the full-size conversion cost more
    than the stem). Same logits and input gradient as an NCHW input, no copy of the full-size map."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class FullSizeCopies(TorchDispatchMode):
        def __init__(self, numel):
            super().__init__()
            self.numel, self.count = numel, 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            if func in (torch.ops.aten.clone.default, torch.ops.aten.copy_.default) and out.numel() == self.numel:
                self.count += 1
            return out

    torch.manual_seed(0)
    cnn = BevDecoderCNN(in_channels=24, num_outputs=2, width=64).eval()  # (24: no other map has its size)
    nhwc = torch.randn(2, 24, 20, 24, requires_grad=True)  # [B, X, Y, C] as LaRa's decoder gives it
    nchw = nhwc.detach().permute(0, 3, 1, 2).contiguous().requires_grad_()
    with FullSizeCopies(nhwc.numel()) as copies:
        out = cnn(nhwc.permute(0, 3, 1, 2))
        out.square().sum().backward()
    assert copies.count == 0
    expected = cnn(nchw)
    expected.square().sum().backward()
    torch.testing.assert_close(out, expected, rtol=1e-4, atol=1e-5)
    # The input gradient sums over kernel taps in another order: equal up to float32 rounding, by norm.
    assert (nhwc.grad.permute(0, 3, 1, 2) - nchw.grad).norm() <= 1e-5 * nchw.grad.norm()


# ----------------------------------------------------------------------------- LaRa


def test_lara_forward_gives_t_logits_on_a_non_square_grid():
    model = tiny_lara()  # grid 20 x 30, queries 10 x 15
    logits = model(*batch())
    assert logits.shape == (2, 2, 20, 30)


def test_return_attention_gives_the_weights_and_the_same_logits():
    model = tiny_lara().eval()
    images, intrinsics, cam_to_ego = batch()
    with torch.no_grad():
        plain = model(images, intrinsics, cam_to_ego)
        logits, attention = model(images, intrinsics, cam_to_ego, return_attention=True)
    tokens = 3 * 4 * 8  # C * h * w for 32 x 64 images at stride 8
    assert attention["input"].shape == (2, 4, 8, tokens)  # [B, cross_heads, N, C*h*w]
    assert attention["decoder"].shape == (2, 2, 10 * 15, 8)  # [B, decoder_heads, Xq*Yq, N]
    assert attention["feat_hw"] == (4, 8)  # (h, w) of each camera's token grid
    torch.testing.assert_close(attention["input"].sum(-1), torch.ones(2, 4, 8))
    torch.testing.assert_close(logits, plain, atol=1e-5, rtol=1e-5)


def test_a_batch_with_the_wrong_camera_count_or_image_size_names_images():
    model = tiny_lara(cameras=3, image_size=(32, 64))
    with pytest.raises(ValueError, match="images has 2 cameras.*num_cameras=3"):
        model(*batch(cameras=2))
    with pytest.raises(ValueError, match=r"images are 40 x 64 .*image_size=\[32, 64\]"):
        model(*batch(height=40))


def test_cam_idx_inside_the_model_rejects_5_cameras_for_6():
    model = tiny_lara(cameras=6, input_embedding=CameraIndexEmbedding(num_cameras=6), num_cameras=None)
    with pytest.raises(ValueError, match="5 cameras.*num_cameras=6"):
        model(*batch(cameras=5))


def test_query_embedding_for_the_wrong_grid_is_rejected():
    with pytest.raises(ValueError, match=r"grid_shape=\(20, 30\).*needs \(10, 15\)"):
        tiny_lara(query_embedding=CoordsRadialQuery(grid_shape=(20, 30)))


def test_azimuth_bias_prefers_the_latents_home_direction_and_fades_out():
    model = tiny_lara(azimuth_bias_kappa=4.0).eval()
    n = model.latents.shape[0]
    # Logit bias of latent j towards direction a is kappa cos(a - 2 pi j / N).
    angles = torch.tensor([0.0, torch.pi / 2, torch.pi])
    bias = model.azimuth_prior.bias(torch.stack([angles.cos(), angles.sin()], dim=-1))  # [N, 3]
    assert bias.shape == (n, 3)
    home = 2 * torch.pi * torch.arange(n) / n
    torch.testing.assert_close(bias, 4.0 * torch.cos(angles[None] - home[:, None]), atol=1e-5, rtol=0)
    assert bias[:, 1].argmax().item() == n // 4  # facing left: the latent whose home is 90 deg

    images, intrinsics, cam_to_ego = batch()
    with torch.no_grad():
        biased = model(images, intrinsics, cam_to_ego)
        model.azimuth_prior.set_scale(0.0)
        faded = model(images, intrinsics, cam_to_ego)
        model.azimuth_prior.kappa.fill_(0.0)
        model.azimuth_prior.set_scale(1.0)
        off = model(images, intrinsics, cam_to_ego)
    torch.testing.assert_close(faded, off)
    assert (biased - off).abs().max() > 1e-4


def test_a_faded_azimuth_bias_stays_faded_in_a_saved_model():
    model = tiny_lara(azimuth_bias_kappa=4.0)
    model.azimuth_prior.set_scale(0.0)
    state = model.state_dict()
    restored = tiny_lara(azimuth_bias_kappa=4.0)
    restored.load_state_dict(state)
    assert restored.azimuth_prior.scale.item() == 0.0  # evaluating the checkpoint keeps the bias off
    # a checkpoint from before the scale was saved loads with the unfaded bias it was trained with
    old = {k: v for k, v in state.items() if k != "azimuth_prior.scale"}
    restored.load_state_dict(old)
    assert restored.azimuth_prior.scale.item() == 1.0
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        model.azimuth_prior.set_scale(1.5)


def test_learned_azimuth_kappa_gets_a_gradient():
    model = tiny_lara(azimuth_bias_kappa=1.0, azimuth_bias_learned=True)
    assert isinstance(model.azimuth_prior.kappa, torch.nn.Parameter)
    model(*batch()).mean().backward()
    assert model.azimuth_prior.kappa.grad is not None and model.azimuth_prior.kappa.grad.abs() > 0


def test_paper_options_are_off_by_default():
    model = tiny_lara()
    assert model.azimuth_prior is None and not model.decoder_block.residual and model.encoder_block.residual
    assert model.latents.std().item() == pytest.approx(0.02, rel=0.3)


@pytest.mark.slow  # 30 training steps: 30 s alone on 2 cores, minutes when they are shared
def test_a_few_dozen_steps_on_one_batch_reduce_the_loss():
    torch.manual_seed(0)
    model = tiny_lara(grid=BevGrid(-8, 8, -8, 8, 1.0), query_downsample=2, num_outputs=1)
    images, intrinsics, cam_to_ego = batch(b=2)
    # A fixed target: a box in front of the car and one on the left.
    target = torch.zeros(2, 1, 16, 16)
    target[:, :, 10:13, 7:9] = 1.0
    target[1, :, 6:8, 12:15] = 1.0
    optimiser = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        loss = F.binary_cross_entropy_with_logits(model(images, intrinsics, cam_to_ego), target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses


def test_an_encoder_name_timm_lacks_is_named_with_the_close_ones():
    from lara.model.image_encoder import ImageEncoder

    with pytest.raises(ValueError, match=r"encoder.name='efficientnet_b44': timm has no such model \(close: .*efficientnet_b4"):
        ImageEncoder("efficientnet_b44")
