"""Pretrain the image encoder on SimScenes per-camera vehicle masks, once, cached.

The paper starts from an ImageNet-pretrained EfficientNet-B4; the CPU encoder has no such
weights here. This pretraining gives it features for vehicles with a task that needs no BEV
geometry and no calibration: for every pixel of every camera image, does it show a vehicle
(lara.data.simscenes.camera_masks)? A small head on the encoder's stride-8 map (conv3x3 ->
ReLU -> conv1x1, logits upsampled bilinearly to the image) is trained with it by BCE and then
dropped. What is kept is the encoder's state dict (backbone and fusion convs), at a path keyed
by a hash of every setting that changes it (`checkpoint_path`): a second call with the same
settings finds it and trains nothing. `trainability=pretrained_encoder` loads it, and a training
run that finds none pretrains it first (`ensure_checkpoint`, lara.training.build).

The images are SimScenes train-split samples of the BEV training's data seed, indices
0..num_samples-1 for training and the next eval_samples for the mask IoU it reports: never a
val or test sample.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from torch import nn

from lara.atomic import atomic_write, read_json, write_json
from lara.data.batch import IMAGENET_MEAN, IMAGENET_STD
from lara.data.simscenes.camera_masks import camera_mask_arrays
from lara.data.simscenes.dataset import RENDER_VERSION, SimScenes
from lara.training.module import make_adamw

log = logging.getLogger(__name__)

# Bump whenever this file changes what a pretraining produces: old checkpoints are then not reused.
PRETRAIN_VERSION = 1
TASKS = ("vehicle_masks",)
# Settings that change where the checkpoint is kept, not what it holds.
UNKEYED = ("cache_dir", "log_every")


def _plain(cfg) -> dict:
    """A DictConfig or mapping -> a plain dict (resolved)."""
    from omegaconf import DictConfig, OmegaConf

    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)


def pretrained_encoder_config(encoder_cfg) -> dict:
    """The encoder pretrained for `encoder_cfg`: always a fused one, whose stride-8 map the mask head reads.

    An unfused encoder (model=cvt reads the two backbone maps) is pretrained as its fused twin, the
    same backbone with the fusion convs, and then loads that checkpoint's backbone part
    (lara.model.image_encoder.load_encoder_checkpoint): the same file a LaRa run of that backbone
    loads, so LaRa and the baselines start from one pretrained backbone.
    """
    encoder_cfg = _plain(encoder_cfg)
    if not encoder_cfg.get("fuse", True):
        twin_lacks = [k for k in ("taps",) if encoder_cfg.get(k) is not None]
        if isinstance(encoder_cfg.get("pixel_offset"), (list, tuple)):
            twin_lacks.append("pixel_offset")
        if twin_lacks:
            raise ValueError(
                "encoder_pretraining: an unfused encoder is pretrained as its fused twin, which has no "
                + ", ".join(f"encoder.{k}={encoder_cfg[k]}" for k in twin_lacks)
                + "; choose a trainability without encoder pretraining (e.g. trainability=paper)")
    return {k: v for k, v in encoder_cfg.items() if k != "fuse"}  # the class default: fused


def pretraining_settings(encoder_cfg, pretraining) -> dict:
    """Everything that changes the pretrained weights (the cache key hashes this)."""
    encoder_cfg, pretraining = pretrained_encoder_config(encoder_cfg), _plain(pretraining)
    if encoder_cfg.get("checkpoint"):
        raise ValueError(
            f"encoder.checkpoint={encoder_cfg['checkpoint']}: the encoder pretraining starts from "
            "encoder.pretrained (timm) or from scratch, and trainability=pretrained_encoder sets the "
            "checkpoint itself; set encoder.checkpoint=null"
        )
    if pretraining.get("task") not in TASKS:
        raise ValueError(f"encoder_pretraining.task={pretraining.get('task')!r}: must be one of {list(TASKS)}")
    return {
        "pretrain_version": PRETRAIN_VERSION,
        "render_version": RENDER_VERSION,
        "encoder": {k: v for k, v in encoder_cfg.items() if k != "checkpoint"},
        "pretraining": {k: v for k, v in pretraining.items() if k not in UNKEYED},
    }


def checkpoint_path(encoder_cfg, pretraining) -> Path:
    """<cache_dir>/<encoder name>-<task>-<hash of the settings>.pt"""
    settings = pretraining_settings(encoder_cfg, pretraining)
    key = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]
    name = f"{settings['encoder'].get('name', 'encoder')}-{settings['pretraining']['task']}-{key}.pt"
    return Path(_plain(pretraining)["cache_dir"]).expanduser() / name


def ensure_checkpoint(encoder_cfg, pretraining) -> Path:
    """The cached checkpoint of these settings, pretrained now when there is none (what
    `python src/pretrain_encoder.py` with the same settings would make), so a run of the recipe
    needs no step before it. Logged as it goes: about 3 minutes on 2 cores for the CPU recipe."""
    path = checkpoint_path(encoder_cfg, pretraining)
    if not path.is_file():
        log.warning("encoder_pretraining: no pretrained encoder at %s for these settings; pretraining it now "
                    "(python src/pretrain_encoder.py with the same encoder=... and encoder_pretraining.*=... "
                    "makes the same file; cached for every later run)", path)
        # The pretraining seeds torch's global generator; the caller's state is put back after it, so
        # the run that pretrains initialises its model exactly as a later run that finds the file.
        with torch.random.fork_rng(devices=[]):
            pretrain_encoder(encoder_cfg, pretraining)
    return path


@contextmanager
def _one_pretraining_at_a_time(path: Path):
    """An exclusive flock on <path>.lock: a second process (a DDP rank, a parallel sweep point)
    waits for the first one's pretraining and then finds its checkpoint instead of training its own."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(f"{path.name}.lock"), "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("encoder pretraining: another process is pretraining %s; waiting for it", path.name)
            fcntl.flock(lock, fcntl.LOCK_EX)
        yield  # the kernel drops the lock when the file closes, however the holder ends


def mask_head(in_channels: int, hidden: int) -> nn.Sequential:
    """Per-pixel vehicle logit at stride 8: [N, c, h, w] -> [N, 1, h, w]."""
    return nn.Sequential(nn.Conv2d(in_channels, hidden, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(hidden, 1, 1))


def _normalise(images_uint8: torch.Tensor) -> torch.Tensor:
    """[N, H, W, 3] uint8 -> [N, 3, H, W] float, ImageNet-normalised, channels-last memory."""
    mean = torch.from_numpy(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.from_numpy(IMAGENET_STD).view(1, 3, 1, 1)
    x = images_uint8.permute(0, 3, 1, 2).float().div_(255.0)
    return ((x - mean) / std).contiguous(memory_format=torch.channels_last)


def _logits(encoder: nn.Module, head: nn.Module, images_uint8: torch.Tensor) -> torch.Tensor:
    """[N, H, W, 3] uint8 -> vehicle logits [N, H, W] at full resolution."""
    h, w = images_uint8.shape[1:3]
    out = head(encoder(_normalise(images_uint8)))  # [N, 1, h/8, w/8]
    return F.interpolate(out, size=(h, w), mode="bilinear", align_corners=False)[:, 0]


@torch.no_grad()
def mask_iou(encoder: nn.Module, head: nn.Module, images: torch.Tensor, masks: torch.Tensor, batch: int) -> float:
    """IoU of the predicted vehicle pixels (logit > 0) over all the given images."""
    encoder.eval(), head.eval()
    inter = union = 0
    for i in range(0, len(images), batch):
        pred = _logits(encoder, head, images[i : i + batch]) > 0
        gt = masks[i : i + batch]
        inter += int((pred & gt).sum())
        union += int((pred | gt).sum())
    return inter / union if union else float("nan")


def _train(encoder_cfg: dict, p: dict) -> tuple[nn.Module, dict]:
    """Render the images and masks, train encoder + head; the trained encoder and a summary."""
    start = time.perf_counter()
    n_train, n_eval = int(p["num_samples"]), int(p["eval_samples"])
    if n_train < 1 or n_eval < 0:
        raise ValueError(f"encoder_pretraining: num_samples={n_train} must be >= 1 and eval_samples={n_eval} >= 0")
    ds = SimScenes("train", num_samples=n_train + n_eval, seed=int(p["data_seed"]), image_size=tuple(p["image_size"]),
                   rig=p["rig"], progress=False)
    images, masks = camera_mask_arrays(ds, range(n_train + n_eval))  # [S, C, H, W, 3], [S, C, H, W]
    images = torch.from_numpy(images).flatten(0, 1)  # [S*C, H, W, 3] uint8: one camera image per row
    masks = torch.from_numpy(masks).flatten(0, 1)  # [S*C, H, W] bool
    split = n_train * len(ds.cameras)
    render_s = time.perf_counter() - start
    log.info("encoder pretraining: rendered %d images (%d samples x %d cameras) in %.0f s; %.1f %% vehicle pixels",
             len(images), n_train + n_eval, len(ds.cameras), render_s, 100.0 * masks[:split].float().mean().item())

    torch.manual_seed(int(p["seed"]))
    encoder = instantiate(encoder_cfg).to(memory_format=torch.channels_last)
    head = mask_head(encoder.out_channels, int(p["head_width"])).to(memory_format=torch.channels_last)
    params = [*encoder.parameters(), *head.parameters()]
    opt = make_adamw(params, lr=float(p["lr"]), weight_decay=float(p["weight_decay"]))
    steps, batch = int(p["steps"]), int(p["batch_size"])
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 * (1.0 + np.cos(np.pi * min(1.0, s / steps))))
    pos_weight = torch.tensor(float(p["pos_weight"]))
    order = torch.Generator().manual_seed(int(p["seed"]))
    encoder.train(), head.train()
    losses = []
    train_start = time.perf_counter()
    for step in range(steps):
        idx = torch.randint(split, (batch,), generator=order)
        loss = F.binary_cross_entropy_with_logits(_logits(encoder, head, images[idx]), masks[idx].float(),
                                                  pos_weight=pos_weight)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"encoder pretraining: non-finite loss ({loss.item()}) at step {step}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        sched.step()
        losses.append(loss.item())
        if (step + 1) % int(p["log_every"]) == 0 or step + 1 == steps:
            log.info("encoder pretraining: step %d / %d, loss %.4f (mean of the last %d)", step + 1, steps,
                     float(np.mean(losses[-int(p["log_every"]):])), min(len(losses), int(p["log_every"])))
    train_s = time.perf_counter() - train_start
    iou = mask_iou(encoder, head, images[split:], masks[split:], batch) if n_eval else float("nan")
    summary = {
        "seconds_render": round(render_s, 1),
        "seconds_train": round(train_s, 1),
        "seconds_total": round(time.perf_counter() - start, 1),
        "threads": torch.get_num_threads(),
        "final_loss": float(np.mean(losses[-int(p["log_every"]):])),
        "eval_mask_iou": iou,
        "eval_images": len(images) - split,
    }
    return encoder, summary


def pretrain_encoder(encoder_cfg, pretraining) -> dict:
    """Pretrain (or find) the encoder of these settings; its record (path, settings, times, mask IoU).

    The record is also kept beside the checkpoint (<path>.json), so a second call reports the
    time the pretraining took.
    """
    encoder_cfg, pretraining = pretrained_encoder_config(encoder_cfg), _plain(pretraining)
    path = checkpoint_path(encoder_cfg, pretraining)
    record_path = path.with_suffix(".json")
    with _one_pretraining_at_a_time(path):
        if path.is_file():
            return {**_cached_record(path, record_path), "reused": True}
        encoder, summary = _train(encoder_cfg, pretraining)
        record = {"path": str(path), "settings": pretraining_settings(encoder_cfg, pretraining), **summary}
        # the record first, then the checkpoint, each atomically: a found checkpoint always has its record
        write_json(record_path, record, indent=1)
        weights = {k: v.contiguous() for k, v in encoder.state_dict().items()}
        atomic_write(path, lambda fh: torch.save(weights, fh))
    return {**record, "reused": False}


def _cached_record(path: Path, record_path: Path) -> dict:
    """The record kept beside a cached checkpoint; only its path when it is missing or unreadable
    (the checkpoint is still used: the record only reports how it was made)."""
    record = read_json(record_path)
    if record is None and record_path.exists():
        log.warning("encoder pretraining: cannot read %s; using %s without its record", record_path, path)
    return record if isinstance(record, dict) else {"path": str(path)}
