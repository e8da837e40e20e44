"""Image encoder E: a timm backbone cut after its stride-16 stage, fused to one stride-8 map.

As in the official LaRa code (EfficientNet-B4 truncated after block 21): the stride-16 map is
upsampled (bilinear) onto the stride-8 map, concatenated with it, and two conv3x3-BN-ReLU give
`out_channels` (c = 128).

With symmetric padding stride-8 cell u is centred on pixel 8u and stride-16 cell k on 16k, so
stride-8 cell u must read the stride-16 map at k = u / 2. `stride16_resize="centres"` does that
(align_corners over 2 n16 - 1 cells, the last row / column replicated when the stride-8 map has
2 n16); "stretch" is the official code's resize to the stride-8 size with align_corners, which
reads k = u (n16 - 1) / (n8 - 1): the same when n8 = 2 n16 - 1 (e.g. 56 x 120 images), up to
half a stride-16 cell (8 px) off at the far edge when n8 = 2 n16 (e.g. 224 x 480 images).
"""

from __future__ import annotations

import difflib
import os
import socket
from pathlib import Path
from urllib.parse import urlparse

import timm
import torch
from torch import nn

from lara.model.resize import bilinear_resize

HUB_TIMEOUT_S = 3.0


def _feature_index(model: nn.Module, reduction: int, name: str) -> int:
    """Index in timm's feature_info of the last feature map at the given reduction."""
    hits = [i for i, f in enumerate(model.feature_info) if f["reduction"] == reduction]
    if not hits:
        found = [f["reduction"] for f in model.feature_info]
        raise ValueError(f"encoder.name={name}: timm model has no stride-{reduction} feature map (has {found})")
    return hits[-1]


def _pretrained_host(name: str) -> tuple[str, int]:
    """Host and port the timm weights of `name` would be downloaded from."""
    cfg = timm.models.get_pretrained_cfg(name)
    if cfg is not None and cfg.hf_hub_id:
        url = os.environ.get("HF_ENDPOINT", "https://huggingface.co")
    elif cfg is not None and cfg.url:
        url = cfg.url
    else:
        raise ValueError(f"encoder.name={name}: timm has no pretrained weights for it; set encoder.pretrained=false")
    parsed = urlparse(url)
    return parsed.hostname or url, parsed.port or (443 if parsed.scheme == "https" else 80)


def _require_hub(name: str) -> None:
    """Fail in seconds, with the way out, when pretrained weights cannot be downloaded."""
    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "", "false", "False"):
        return  # the user asked the hub to read its local cache: let it
    host, port = _pretrained_host(name)
    try:
        socket.create_connection((host, port), timeout=HUB_TIMEOUT_S).close()
    except OSError as err:
        raise RuntimeError(
            f"encoder.pretrained=true but the weights of {name} cannot be downloaded ({host}:{port} is "
            f"unreachable: {err}). Pass a local file instead: encoder.checkpoint=/path/to/weights "
            f"(a timm/torch state dict of {name}), or set encoder.pretrained=false."
        ) from err


def load_encoder_checkpoint(encoder: nn.Module, path: str | os.PathLike) -> None:
    """Load encoder.checkpoint, a torch state dict (optionally wrapped in 'state_dict' / 'model').

    A whole ImageEncoder state dict (keys backbone.* and fuse.*, as src/pretrain_encoder.py
    writes it) loads into the backbone and the fusion convs (an unfused encoder takes its
    backbone.* part). Any other is a timm state dict of
    the backbone: keys of the parts that were cut away (later stages, classifier) are ignored,
    and the fusion convs keep their init. Any key the module needs and the file lacks is an error.
    """
    state = read_state_dict(path)
    load_state(encoder if any(k.startswith("fuse.") for k in state) else encoder.backbone, state, path)


def read_state_dict(path: str | os.PathLike) -> dict:
    """The state dict in a torch file, unwrapped from 'state_dict' / 'model' and DDP's 'module.'."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"encoder.checkpoint={path}: no such file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for a corrupt file
        raise RuntimeError(f"encoder.checkpoint={path}: cannot be read as a torch state dict ({err})") from err
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise RuntimeError(f"encoder.checkpoint={path}: holds a {type(state).__name__}, not a state dict")
    return {k.removeprefix("module."): v for k, v in state.items()}


def load_state(model: nn.Module, state: dict, path: str | os.PathLike) -> None:
    """Load the keys `model` needs from `state` (read from `path`), strictly; extra keys are ignored."""
    needed = model.state_dict()
    missing = [k for k in needed if k not in state]
    if missing:
        raise RuntimeError(
            f"encoder.checkpoint={path}: lacks {len(missing)} of the {len(needed)} weights it needs, "
            f"e.g. {missing[:3]} (is it a state dict of this encoder.name?)"
        )
    mismatched = [k for k in needed if state[k].shape != needed[k].shape]
    if mismatched:
        k = mismatched[0]
        raise RuntimeError(
            f"encoder.checkpoint={path}: {k} has shape {list(state[k].shape)}, the model expects {list(needed[k].shape)}"
        )
    model.load_state_dict({k: state[k] for k in needed}, strict=True)


STRIDE16_RESIZES = ("centres", "stretch")

# The receptive-field centre of the fused map's cell u, pixel stride * u + offset, of the shipped
# encoders (timm architecture, strides) -> offset, each measured by the gradient of one cell with
# respect to the image (tests/test_paper_fidelity.py, which checks this table). "Same" padding
# pads right / bottom, so TF ports are centred further right and down than symmetric ones.
MEASURED_PIXEL_OFFSETS = {
    ("mobilenetv3_small_100", (8, 16)): 0.0,
    ("efficientnet_b4", (8, 16)): 0.0,
    ("tf_efficientnet_b4", (8, 16)): 15.0,
    ("tf_efficientnet_b0", (16, 32)): 19.2,  # Lift-Splat's
    ("resnet101", (8, 16)): 0.0,  # Simple-BEV's
}
# (offset, stride16_resize) pairs kept on purpose: conventions=v1 re-runs the tables measured before
# the measurement with rays through 8u + 3.5 and the official stretched resize.
KEPT_PIXEL_OFFSETS = {(3.5, "stretch"): "conventions=v1"}


def check_pixel_offset(name: str, strides, fused: bool, pixel_offset: float, stride16_resize: str) -> None:
    """Refuse a pixel_offset that a shipped encoder's cells are not centred at (MEASURED_PIXEL_OFFSETS)."""
    measured = MEASURED_PIXEL_OFFSETS.get((name.split(".")[0], tuple(strides)))
    if not fused or measured is None or pixel_offset == measured or (pixel_offset, stride16_resize) in KEPT_PIXEL_OFFSETS:
        return
    raise ValueError(
        f"encoder.pixel_offset={pixel_offset:g}: the cells of {name} are centred at pixel {strides[0]}u + {measured:g} "
        f"(measured, docs/paper_fidelity.md), so its rays would miss the pixels its features see; set "
        f"encoder.pixel_offset={measured:g}"
    )


def upsample_stride16(x16: torch.Tensor, size8, mode: str = "centres") -> torch.Tensor:
    """[N, C, h16, w16] -> [N, C, h8, w8]: stride-8 cell u reads the stride-16 map at u / 2 ("centres")."""
    if mode == "stretch":
        return bilinear_resize(x16, size8, align_corners=True)
    h16, w16 = x16.shape[-2:]
    up = bilinear_resize(x16, (2 * h16 - 1, 2 * w16 - 1), align_corners=True)
    pad_h, pad_w = size8[0] - up.shape[-2], size8[1] - up.shape[-1]  # 0 or 1 each (ceil-mode strides)
    # The last row / column repeated, as F.pad(mode="replicate") would, but by concatenation: torch
    # 2.14's inductor fails a stride assertion in replication_pad2d_backward on channels-last maps,
    # which broke torch.compile of every fused encoder whose images pad (224 x 480 among them).
    if pad_h:
        up = torch.cat([up, up[..., -1:, :].expand(-1, -1, pad_h, -1)], dim=-2)
    if pad_w:
        up = torch.cat([up, up[..., :, -1:].expand(-1, -1, -1, pad_w)], dim=-1)
    return up


def conv_bn_relu(in_channels: int, out_channels: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
    )


class ImageEncoder(nn.Module):
    """[N, 3, H, W] -> [N, out_channels, ceil(H / s), ceil(W / s)], s = strides[0] (8: LaRa's).

    strides: the (fine, coarse) feature maps fused, (8, 16) as in LaRa; (16, 32) is Lift-Splat's
    camera encoder (its "Up" block is the same upsample-concat-two-convs). fuse=false returns the
    two backbone maps unfused, [[N, c_fine, H / s0, W / s0], [N, c_coarse, H / s1, W / s1]]
    (CVT's two scales); `channels` holds their widths, `stride` the fine one.
    taps (unfused only): the timm module names whose outputs are the two maps, instead of the ends
    of the stride-s and stride-2s stages; e.g. CVT's official layers, the first block of the
    stride-4 and of the stride-16 stage of EfficientNet-B4, are taps [blocks.1.0, blocks.3.0] with
    strides [4, 16] (checked on a probe image when built). Only the modules up to the last tap are kept.

    pretrained: download timm's ImageNet weights (needs the hub); checkpoint: a local state-dict
    file of the same timm model, or of this whole encoder (src/pretrain_encoder.py), which takes
    precedence and needs no network. backbone_kwargs go to timm.create_model, e.g. {bn_eps: 1e-3,
    bn_momentum: 0.01, drop_path_rate: 0.2} (the official EfficientNet-B4: TF batch-norm
    constants, stochastic depth scaled by block index). pixel_offset: output cell u sees image
    pixel s u + pixel_offset, the centre of its receptive field (measured per encoder by
    tests/test_paper_fidelity.py; rays go through that pixel); unfused, one per map
    ([fine, coarse], or one number for both). `pixel_offsets` holds one per output map.
    """

    def __init__(
        self,
        name: str = "efficientnet_b4",
        pretrained: bool = False,
        checkpoint: str | None = None,
        out_channels: int = 128,
        backbone_kwargs: dict | None = None,
        pixel_offset=0.0,
        stride16_resize: str = "centres",
        strides=(8, 16),
        fuse: bool = True,
        taps=None,
    ):
        super().__init__()
        strides = tuple(int(s) for s in strides)
        self.fused = bool(fuse)
        taps = None if taps is None else tuple(str(t) for t in taps)
        if taps is not None and (self.fused or len(taps) != 2):
            raise ValueError(f"encoder.taps={list(taps)}: two module names, and only with encoder.fuse=false")
        if len(strides) != 2 or not (strides[1] == 2 * strides[0] or (taps and strides[1] > strides[0])):
            raise ValueError(f"encoder.strides={list(strides)}: must be [s, 2 s], a fine map and one twice as coarse "
                             "(e.g. [8, 16]); other pairs need encoder.taps")
        self.strides = strides
        self.stride = strides[0]  # output cell u sees pixel stride * u + pixel_offset
        if stride16_resize not in STRIDE16_RESIZES:
            raise ValueError(f"encoder.stride16_resize={stride16_resize!r} is unknown; choose one of {list(STRIDE16_RESIZES)}")
        self.stride16_resize = stride16_resize
        offsets = (float(pixel_offset),) if isinstance(pixel_offset, (int, float)) else tuple(float(o) for o in pixel_offset)
        if len(offsets) != (1 if self.fused else len(offsets)) or len(offsets) > 2:
            raise ValueError(f"encoder.pixel_offset={list(offsets)}: one number for a fused encoder, one or two "
                             "([fine, coarse]) for an unfused one")
        self.pixel_offsets = offsets if self.fused or len(offsets) == 2 else offsets * 2
        self.pixel_offset = self.pixel_offsets[0]
        check_pixel_offset(name, strides, self.fused, self.pixel_offset, stride16_resize)
        if not timm.is_model(name):
            close = difflib.get_close_matches(name.split(".")[0], timm.list_models(), n=3)
            raise ValueError(f"encoder.name={name!r}: timm has no such model" + (f" (close: {', '.join(close)})" if close else ""))
        use_hub = bool(pretrained) and not checkpoint
        if use_hub:
            _require_hub(name)
        backbone = timm.create_model(name, pretrained=use_hub, **dict(backbone_kwargs or {}))
        self.taps = taps
        if taps is None:
            self.indices = [_feature_index(backbone, s, name) for s in strides]
            # Drop the stages after the coarse map and the classifier: they are never used.
            backbone.prune_intermediate_layers(self.indices, prune_norm=True, prune_head=True)
            self.channels = tuple(backbone.feature_info[i]["num_chs"] for i in self.indices)
        else:
            # timm's FX feature extractor keeps only the modules the taps need.
            known = dict(backbone.named_modules())
            unknown = [t for t in taps if t not in known]
            if unknown:
                raise ValueError(f"encoder.taps={list(taps)}: {name} has no module {unknown[0]!r} "
                                 f"(its modules are named like {', '.join(list(known)[1:4])}, ...)")
            backbone = timm.models.create_feature_extractor(backbone, return_nodes={t: str(i) for i, t in enumerate(taps)})
            self.channels = self._probe_taps(backbone, name, taps, strides)
        self.backbone = backbone
        if self.fused:
            c_fine, c_coarse = self.channels
            self.out_channels = out_channels
            self.fuse = nn.Sequential(conv_bn_relu(c_fine + c_coarse, out_channels), conv_bn_relu(out_channels, out_channels))
        else:
            self.out_channels = None  # two maps: see `channels`
            self.fuse = None
        if checkpoint:
            load_encoder_checkpoint(self, checkpoint)

    @staticmethod
    def _probe_taps(backbone: nn.Module, name: str, taps, strides) -> tuple[int, int]:
        """The widths of the tapped maps, after checking their strides on a probe image."""
        size = 4 * strides[1]
        was_training = backbone.training
        with torch.no_grad():
            maps = list(backbone.eval()(torch.zeros(1, 3, size, size)).values())
        backbone.train(was_training)
        found = [size // m.shape[-1] for m in maps]
        if found != list(strides):
            raise ValueError(f"encoder.taps={list(taps)} of {name} give strides {found}, not encoder.strides={list(strides)}")
        return tuple(m.shape[1] for m in maps)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"image encoder expects images [N, 3, H, W], got {list(images.shape)}")
        if self.taps is not None:
            fine, coarse = self.backbone(images).values()
        else:
            fine, coarse = self.backbone.forward_intermediates(images, indices=self.indices, intermediates_only=True)
        if not self.fused:
            return [fine, coarse]
        return self.fuse(torch.cat([fine, upsample_stride16(coarse, fine.shape[-2:], self.stride16_resize)], dim=1))
