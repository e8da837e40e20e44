"""Pretrain the image encoder on SimScenes per-camera vehicle masks (and depth), once, cached.

The paper starts from an ImageNet-pretrained EfficientNet-B4; the CPU encoder has no such
weights here. This pretraining gives it features for vehicles with a task that needs no BEV
geometry and no calibration: for every pixel of every camera image, does it show a vehicle
(lara.data.simscenes.camera_masks)? A small head on the encoder's stride-8 map (conv3x3 ->
ReLU -> conv1x1, logits upsampled bilinearly to the image) is trained with it by BCE and then
dropped. The task vehicle_masks_depth gives the head a second output, the log of each pixel's
depth (the renderer's, lara.data.simscenes.renderer), trained by L1 beside the masks with the
weight depth_weight: a target of the pretraining only, never an input of the BEV model.
What is kept is the encoder's state dict (backbone and fusion convs), at a path keyed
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
TASKS = ("vehicle_masks", "vehicle_masks_depth")
# Depth targets are clamped to this range (m) before their log: the nearest face and the far ground.
DEPTH_RANGE = (0.5, 100.0)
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
    task, depth_weight = pretraining.get("task"), pretraining.get("depth_weight")
    if task not in TASKS:
        raise ValueError(f"encoder_pretraining.task={task!r}: must be one of {list(TASKS)}")
    is_weight = isinstance(depth_weight, (int, float)) and not isinstance(depth_weight, bool) and depth_weight > 0
    if task == "vehicle_masks_depth" and not is_weight:
        raise ValueError(f"encoder_pretraining.depth_weight={depth_weight!r}: task=vehicle_masks_depth needs a "
                         "weight > 0 for its depth loss")
    if task != "vehicle_masks_depth" and depth_weight is not None:
        raise ValueError(f"encoder_pretraining.depth_weight={depth_weight!r}: only task=vehicle_masks_depth has a "
                         f"depth loss (task={task}); set it to null or choose that task")
    return {
        "pretrain_version": PRETRAIN_VERSION,
        "render_version": RENDER_VERSION,
        "encoder": {k: v for k, v in encoder_cfg.items() if k != "checkpoint"},
        # A setting left null is left out, so a new option keeps the files of the settings before it.
        "pretraining": {k: v for k, v in pretraining.items() if k not in UNKEYED and v is not None},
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


def mask_head(in_channels: int, hidden: int, outputs: int = 1) -> nn.Sequential:
    """Per-pixel maps at stride 8: [N, c, h, w] -> [N, outputs, h, w] (the vehicle logit, then the log depth)."""
    return nn.Sequential(nn.Conv2d(in_channels, hidden, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(hidden, outputs, 1))


def _normalise(images_uint8: torch.Tensor) -> torch.Tensor:
    """[N, H, W, 3] uint8 -> [N, 3, H, W] float, ImageNet-normalised, channels-last memory."""
    mean = torch.from_numpy(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.from_numpy(IMAGENET_STD).view(1, 3, 1, 1)
    x = images_uint8.permute(0, 3, 1, 2).float().div_(255.0)
    return ((x - mean) / std).contiguous(memory_format=torch.channels_last)


def _head_maps(encoder: nn.Module, head: nn.Module, images_uint8: torch.Tensor) -> torch.Tensor:
    """[N, H, W, 3] uint8 -> the head's maps [N, outputs, H, W] at full resolution (channel 0: vehicle logit)."""
    h, w = images_uint8.shape[1:3]
    out = head(encoder(_normalise(images_uint8)))  # [N, outputs, h/8, w/8]
    return F.interpolate(out, size=(h, w), mode="bilinear", align_corners=False)


def log_depth_target(depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth [N, H, W] (m, inf = sky) -> (log of the depth clamped to DEPTH_RANGE, mask of the pixels with one)."""
    valid = torch.isfinite(depth)
    return torch.log(depth.nan_to_num(posinf=DEPTH_RANGE[1]).clamp(*DEPTH_RANGE)), valid


def depth_l1(pred_log: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """Mean |log depth error| over the pixels that show a surface (sky has no depth)."""
    target, valid = log_depth_target(depth)
    return (pred_log - target).abs()[valid].mean()


@torch.no_grad()
def held_out_scores(encoder: nn.Module, head: nn.Module, images: torch.Tensor, masks: torch.Tensor, batch: int,
                    depths: torch.Tensor | None = None) -> dict:
    """IoU of the predicted vehicle pixels (logit > 0) over all the given images, and with `depths`
    the mean |log depth error| over their pixels that show a surface."""
    encoder.eval(), head.eval()
    inter = union = 0
    err_sum, err_count = 0.0, 0
    for i in range(0, len(images), batch):
        maps = _head_maps(encoder, head, images[i : i + batch])
        pred, gt = maps[:, 0] > 0, masks[i : i + batch]
        inter += int((pred & gt).sum())
        union += int((pred | gt).sum())
        if depths is not None:
            target, valid = log_depth_target(depths[i : i + batch])
            err_sum += float((maps[:, 1] - target).abs()[valid].sum())
            err_count += int(valid.sum())
    scores = {"eval_mask_iou": inter / union if union else float("nan")}
    if depths is not None:
        scores["eval_depth_log_l1"] = err_sum / err_count if err_count else float("nan")
    return scores


def _train(encoder_cfg: dict, p: dict) -> tuple[nn.Module, dict]:
    """Render the images and masks, train encoder + head; the trained encoder and a summary."""
    start = time.perf_counter()
    n_train, n_eval = int(p["num_samples"]), int(p["eval_samples"])
    if n_train < 1 or n_eval < 0:
        raise ValueError(f"encoder_pretraining: num_samples={n_train} must be >= 1 and eval_samples={n_eval} >= 0")
    ds = SimScenes("train", num_samples=n_train + n_eval, seed=int(p["data_seed"]), image_size=tuple(p["image_size"]),
                   rig=p["rig"], progress=False)
    with_depth = p["task"] == "vehicle_masks_depth"
    # [S, C, H, W, 3], [S, C, H, W], [S, C, H, W] or None
    images, masks, depths = camera_mask_arrays(ds, range(n_train + n_eval), depth=with_depth)
    images = torch.from_numpy(images).flatten(0, 1)  # [S*C, H, W, 3] uint8: one camera image per row
    masks = torch.from_numpy(masks).flatten(0, 1)  # [S*C, H, W] bool
    depths = torch.from_numpy(depths).flatten(0, 1) if with_depth else None  # [S*C, H, W] float32
    split = n_train * len(ds.cameras)
    render_s = time.perf_counter() - start
    log.info("encoder pretraining: rendered %d images (%d samples x %d cameras) in %.0f s; %.1f %% vehicle pixels",
             len(images), n_train + n_eval, len(ds.cameras), render_s, 100.0 * masks[:split].float().mean().item())

    torch.manual_seed(int(p["seed"]))
    encoder = instantiate(encoder_cfg).to(memory_format=torch.channels_last)
    head = mask_head(encoder.out_channels, int(p["head_width"]), 2 if with_depth else 1).to(
        memory_format=torch.channels_last)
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
        maps = _head_maps(encoder, head, images[idx])
        loss = F.binary_cross_entropy_with_logits(maps[:, 0], masks[idx].float(), pos_weight=pos_weight)
        if with_depth:
            loss = loss + float(p["depth_weight"]) * depth_l1(maps[:, 1], depths[idx])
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
    scores = (held_out_scores(encoder, head, images[split:], masks[split:], batch,
                              depths[split:] if with_depth else None)
              if n_eval else {"eval_mask_iou": float("nan")})
    summary = {
        "seconds_render": round(render_s, 1),
        "seconds_train": round(train_s, 1),
        "seconds_total": round(time.perf_counter() - start, 1),
        "threads": torch.get_num_threads(),
        "final_loss": float(np.mean(losses[-int(p["log_every"]):])),
        **scores,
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
