"""Dataset-level BEV IoU (TP / (TP + FP + FN) summed over the whole split, threshold 0.5).

torchmetrics' BinaryJaccardIndex accumulates the confusion counts and sums them across DDP
processes, which is exactly the paper's metric (a per-sample mean reads ~0.8 points lower).
Ignored cells are passed with target = IGNORE.
"""

from __future__ import annotations

import torch
from torch import nn
from torchmetrics.classification import BinaryJaccardIndex

from lara.data.bev import NO_VEHICLE
from lara.records import band_name

IGNORE = -1
# Base names the training logs (the dashboard checks its panels against these).
LOGGED_METRICS = (
    "train/loss",
    "val/loss",
    "val/iou",
    "val/iou_vis40",
    "test/iou",
    "test/iou_vis40",
)


class BevIoU(nn.Module):
    """All IoUs of one split: per task, vehicles with the vis > 40 % rule, per distance band.

    Keys (without the split prefix): `iou` (the first task: vehicle when present), `iou_<task>`
    for every task, and for the vehicle task `iou_vis40` (cells of token-1 vehicles ignored, as
    CVT does) and `iou_<lo>_<hi>m` per distance band (cells outside the band ignored).
    """

    def __init__(self, tasks, distances: torch.Tensor, distance_bands=()):
        super().__init__()
        self.tasks = tuple(tasks)
        self.bands = [(float(lo), float(hi)) for lo, hi in distance_bands]
        for lo, hi in self.bands:
            if not 0 <= lo < hi:
                raise ValueError(f"metrics.distance_bands: band [{lo}, {hi}] must satisfy 0 <= lo < hi")
        self.register_buffer("distances", torch.as_tensor(distances, dtype=torch.float32), persistent=False)
        names = [f"iou_{t}" for t in self.tasks]
        if "vehicle" in self.tasks:
            names += ["iou_vis40"] + [band_name(lo, hi) for lo, hi in self.bands]
        self.metrics = nn.ModuleDict(
            {n: BinaryJaccardIndex(threshold=0.5, ignore_index=IGNORE, validate_args=False) for n in names}
        )

    def update(self, logits: torch.Tensor, bev: torch.Tensor, visibility: torch.Tensor) -> None:
        """logits, bev [B, T, X, Y]; visibility [B, X, Y] uint8 (255 = no vehicle)."""
        probs = torch.sigmoid(logits.float())
        target = bev.long()
        for t, task in enumerate(self.tasks):
            self.metrics[f"iou_{task}"].update(probs[:, t], target[:, t])
        if "vehicle" in self.tasks:
            t = self.tasks.index("vehicle")
            p, y = probs[:, t], target[:, t]
            low_vis = visibility == 1
            self.metrics["iou_vis40"].update(p, torch.where(low_vis, IGNORE, y))
            for lo, hi in self.bands:
                outside = (self.distances < lo) | (self.distances >= hi)
                self.metrics[band_name(lo, hi)].update(p, torch.where(outside.expand_as(y), IGNORE, y))

    def compute(self) -> dict[str, float]:
        out = {name: float(m.compute()) for name, m in self.metrics.items()}
        out["iou"] = out[f"iou_{self.tasks[0]}"]
        return out

    def reset(self) -> None:
        for m in self.metrics.values():
            m.reset()


def count_iou(pred: "np.ndarray", target: "np.ndarray", ignore: "np.ndarray | None" = None) -> float:
    """Reference IoU by plain counting (numpy), used by tests and reports."""
    import numpy as np

    keep = np.ones_like(target, dtype=bool) if ignore is None else ~ignore
    p, y = pred.astype(bool) & keep, target.astype(bool) & keep
    tp = np.sum(p & y)
    denom = np.sum(p | y)
    return float(tp / denom) if denom else 0.0


__all__ = ["BevIoU", "LOGGED_METRICS", "IGNORE", "NO_VEHICLE", "count_iou"]
