"""Callbacks: prediction pictures (W&B or PNG), the best validation in the W&B summary, the LR
(each a node of conf/train.yaml `callbacks`), the fade of the azimuth prior, and any `_target_`
callbacks of `callbacks.extra`.

What a W&B run holds (the dashboard, lara.analysis.dashboard, reads these keys):
- history, against `trainer/global_step`: train/loss, val/loss, val/iou..., lr-AdamW,
  val/bev_examples (cameras | ground truth | prediction of every task, titled, with a caption)
  and val/bev_masks (per task the BEV with ground truth and prediction as W&B segmentation
  masks, which the W&B image viewer toggles);
- summary: `best/val/<key>` for every val IoU key (all vehicles, per task, vis > 40 %, per
  distance band), all taken from the validation with the best val/iou (the one the best
  checkpoint holds, as `best` in metrics.json), plus best/step and best/epoch; test/... (last).
Without a W&B logger the same picture is written as a PNG in <run dir>/bev_examples/.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import lightning as L
import numpy as np
import torch
from hydra.utils import get_class, instantiate
from lightning.pytorch.callbacks import LearningRateMonitor
from lightning.pytorch.loggers import WandbLogger

from lara.config_checks import callback_name_problem
from lara.data.batch import denormalise_image
from lara.records import BEST_PREFIX, IMAGE_KEY, LOGGING_CALLBACKS, MASKS_KEY
from lara.training.metrics import count_iou
from lara.model_keys import LARA_TARGET, model_target
from lara.visualise import bev_for_display, example_image, fit_height, with_ego_marker

PNG_DIR = "bev_examples"


def logging_callbacks(cfg) -> list[L.Callback]:
    """The callbacks of a training run besides its checkpoints (run.py `_fit`).

    Each node of `cfg.callbacks` built with Hydra's instantiate: the pictures, the best validation
    in the W&B summary and the LR (only with a logger: LearningRateMonitor refuses a Trainer
    without one), then every `callbacks.extra.<name>`, e.g.
    `+callbacks.extra.early_stop._target_=lightning.pytorch.callbacks.EarlyStopping
    +callbacks.extra.early_stop.monitor=val/iou +callbacks.extra.early_stop.mode=max`.
    `~callbacks.<name>` (or `callbacks.<name>=null`) leaves one out. The azimuth prior's fade
    (azimuth_bias.fade_steps > 0) is part of LaRa's training, not a choice, so it is added here.
    """
    nodes = cfg.callbacks or {}
    for name in sorted(nodes):  # config_checks refuses these first; this guards callers that skip its checks
        problem = callback_name_problem(name)
        if problem:
            raise ValueError(f"callbacks.{name}: {problem}")
    callbacks = []
    for name, expected in LOGGING_CALLBACKS.items():
        node = nodes.get(name)
        if node is None or (name == "learning_rate" and cfg.logger.get("_target_") is None):
            continue
        callback = instantiate(node, _convert_="all")
        if not isinstance(callback, get_class(expected)):
            raise TypeError(f"callbacks.{name}._target_={node.get('_target_')!r} must build a {expected} "
                            "(or a subclass): it is a logging callback, result-neutral in the run records; "
                            "add other callbacks as callbacks.extra.<name>")
        callbacks.append(callback)
    if model_target(cfg) == LARA_TARGET and cfg.azimuth_bias.fade_steps > 0:  # only LaRa has the prior
        callbacks.append(AzimuthPriorFade(cfg.azimuth_bias.fade_steps))
    for name, node in (nodes.get("extra") or {}).items():
        callback = instantiate(node)
        if not isinstance(callback, L.Callback):
            raise TypeError(f"callbacks.extra.{name}._target_={node.get('_target_')!r} must build a Lightning "
                            f"Callback, got {type(callback).__name__}")
        callbacks.append(callback)
    return callbacks


class AzimuthPriorFade(L.Callback):
    """Scales the model's azimuth prior from 1 at step 0 linearly to 0 at step `steps`, and
    keeps it at 0 after (azimuth_bias.fade_steps). The scale is saved with the weights, so the
    checkpoint of a faded run is evaluated without the prior."""

    def __init__(self, steps: int):
        if int(steps) < 1:
            raise ValueError(f"azimuth_bias.fade_steps must be >= 1 to fade, got {steps}")
        self.steps = int(steps)

    def setup(self, trainer, pl_module, stage: str) -> None:
        if getattr(pl_module.model, "azimuth_prior", None) is None:
            raise ValueError(f"azimuth_bias.fade_steps={self.steps} fades the azimuth prior, but the model has "
                             "none (azimuth_bias.kappa=0 and azimuth_bias.learned=false)")

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        # Before the step's forward: step t trains with scale 1 - t / steps.
        pl_module.model.azimuth_prior.set_scale(max(0.0, 1.0 - trainer.global_step / self.steps))


def wandb_loggers(trainer) -> list[WandbLogger]:
    return [lg for lg in trainer.loggers if isinstance(lg, WandbLogger)]


def best_summary(best: dict | None) -> dict:
    """metrics.json's `best` (the validation with the best val/iou) as W&B summary keys."""
    if not best:
        return {}
    out = {f"{BEST_PREFIX}{k}": v for k, v in best.items() if k.startswith("val/") and "iou" in k}
    out.update({f"{BEST_PREFIX}step": best.get("step"), f"{BEST_PREFIX}epoch": best.get("epoch")})
    return out


class BestValSummary(L.Callback):
    """After every validation, the W&B summary gets `best/...` from the best validation so far.

    A plain key per IoU, so bar charts, scatter plots and sweeps read it as it is; the summary
    of `val/...` itself is the last validation. on_validation_end runs after the module has
    appended this validation to its history (module.best_val()).
    """

    def on_validation_end(self, trainer, pl_module):
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        summary = best_summary(pl_module.best_val())
        for logger in wandb_loggers(trainer):
            logger.experiment.summary.update(summary)


def sample_pictures(batch, logits: torch.Tensor, tasks, cameras, step: int, split: str, index: int = 0):
    """(picture, caption, per-task BEV + masks, sample IoUs) of sample `index` of a batch.

    batch: the contract batch (images [B, C, 3, H, W], bev [B, T, X, Y], token [B]);
    logits [B, T, X, Y]. The masks are [X', Y'] uint8 (1 = the task) in display orientation.
    """
    images = [denormalise_image(im) for im in batch["images"][index].detach().cpu().float()]
    targets = batch["bev"][index].detach().cpu().float().numpy()  # [T, X, Y]
    probs = torch.sigmoid(logits[index].detach().float()).cpu().numpy()  # [T, X, Y]
    ious = [count_iou(probs[t] > 0.5, targets[t] > 0.5) for t in range(len(tasks))]
    token = batch["token"][index] if "token" in batch else f"#{index}"
    header = f"{split} sample {token}, step {step}"
    caption = f"{header}; IoU of this sample: " + ", ".join(f"{t} {v:.3f}" for t, v in zip(tasks, ious))
    picture = example_image(images, cameras, targets, probs, tasks, header=header, sample_ious=ious)
    bevs = []
    for t, task in enumerate(tasks):
        prob = fit_height(np.repeat((bev_for_display(probs[t]) * 255).astype(np.uint8)[..., None], 3, axis=2), 200)
        base = with_ego_marker(prob)  # grey = predicted probability
        size = (base.shape[1], base.shape[0])

        def mask(m):
            return cv2.resize(bev_for_display(m).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)

        bevs.append((base, mask(targets[t] > 0.5), mask(probs[t] > 0.5), task, ious[t]))
    return picture, caption, bevs, header


def write_prediction_pngs(batch, logits, tasks, cameras, out_dir, step: int, split: str,
                          num_samples: int = 1) -> list[Path]:
    """The W&B val/bev_examples picture of the first `num_samples` samples as PNGs in out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for index in range(min(num_samples, len(batch["bev"]))):
        picture, _, _, _ = sample_pictures(batch, logits, tasks, cameras, step, split, index)
        token = str(batch["token"][index]) if "token" in batch else str(index)
        path = out_dir / f"{split}_step{step:06d}_{''.join(c if c.isalnum() else '_' for c in token)}.png"
        cv2.imwrite(str(path), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
        paths.append(path)
    return paths


class BevExampleImages(L.Callback):
    """The first sample of every `every_n_val`-th validation (and of every test): its cameras,
    ground truth and prediction of every task, to W&B when a W&B logger is attached, else as a
    PNG in <trainer.default_root_dir>/bev_examples/ (run dir of train.py and eval.py)."""

    def __init__(self, every_n_val: int = 2):
        if int(every_n_val) < 1:
            raise ValueError(f"callbacks.bev_examples.every_n_val must be >= 1, got {every_n_val}")
        self.every_n_val = int(every_n_val)
        self._count = 0
        self._batch = None

    def _keep(self, trainer, batch, outputs, batch_idx):
        if batch_idx == 0 and trainer.is_global_zero:
            self._batch = (batch, outputs)

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0):
        self._keep(trainer, batch, outputs, batch_idx)

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0):
        self._keep(trainer, batch, outputs, batch_idx)

    def on_validation_epoch_end(self, trainer, pl_module):
        if trainer.sanity_checking or self._batch is None or not trainer.is_global_zero:
            self._batch = None
            return
        self._count += 1
        if (self._count - 1) % self.every_n_val:
            self._batch = None
            return
        self._emit(trainer, pl_module, "val")

    def on_test_epoch_end(self, trainer, pl_module):
        if self._batch is not None and trainer.is_global_zero:
            self._emit(trainer, pl_module, "test")

    def _cameras(self, trainer, split: str, num_images: int):
        dm = trainer.datamodule
        dataset = getattr(dm, "datasets", {}).get(split)
        cameras = tuple(getattr(dataset, "cameras", None) or getattr(dm, "cameras", ()))  # eval may drop cameras
        return cameras if len(cameras) == num_images else tuple(f"camera {i}" for i in range(num_images))

    def _emit(self, trainer, pl_module, split: str):
        batch, logits = self._batch
        self._batch = None
        tasks, step = pl_module.tasks, trainer.global_step
        cameras = self._cameras(trainer, split, batch["images"].shape[1])
        loggers = wandb_loggers(trainer)
        if not loggers:
            write_prediction_pngs(batch, logits, tasks, cameras, Path(trainer.default_root_dir) / PNG_DIR, step, split)
            return
        picture, caption, bevs, header = sample_pictures(batch, logits, tasks, cameras, step, split)
        import wandb

        def masks(gt, pred, task):
            labels = {0: "background", 1: task}
            return {"ground_truth": {"mask_data": gt, "class_labels": labels},
                    "prediction": {"mask_data": pred, "class_labels": labels}}

        images = {
            IMAGE_KEY.replace("val/", f"{split}/"): [wandb.Image(picture, caption=caption)],
            MASKS_KEY.replace("val/", f"{split}/"): [
                wandb.Image(base, masks=masks(gt, pred, task),
                            caption=f"{header}; {task}, grey = predicted probability, IoU {iou:.3f}")
                for base, gt, pred, task, iou in bevs],
        }
        for logger in loggers:
            logger.log_metrics(images, step=step)


__all__ = ["AzimuthPriorFade", "BevExampleImages", "BestValSummary", "best_summary", "logging_callbacks",
           "write_prediction_pngs"]
