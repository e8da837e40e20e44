"""The IoU metric is the paper's: TP / (TP + FP + FN) over the whole split, threshold 0.5."""

import numpy as np
import torch

from lara.geometry import BevGrid
from lara.records import band_name
from lara.training.metrics import BevIoU, count_iou

GRID = BevGrid(-4.0, 4.0, -4.0, 4.0, 1.0)  # 8 x 8


def random_split(seed, n=5):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(n, 1, 8, 8, generator=g) * 3
    bev = (torch.rand(n, 1, 8, 8, generator=g) > 0.6).float()
    vis = torch.full((n, 8, 8), 255, dtype=torch.uint8)
    tokens = torch.randint(1, 5, (n, 8, 8), generator=g).to(torch.uint8)
    vis[bev[:, 0] > 0] = tokens[bev[:, 0] > 0]
    return logits, bev, vis


def test_iou_is_dataset_level_and_matches_numpy_counts():
    logits, bev, vis = random_split(0)
    metric = BevIoU(["vehicle"], torch.from_numpy(GRID.distances()), [(0, 2), (2, 10)])
    for b in range(len(logits)):  # batches of one: counts must accumulate, not average
        metric.update(logits[b : b + 1], bev[b : b + 1], vis[b : b + 1])
    got = metric.compute()
    pred = (torch.sigmoid(logits) > 0.5).numpy()[:, 0]
    y = bev.numpy()[:, 0] > 0
    assert np.isclose(got["iou"], count_iou(pred, y))
    per_sample_mean = np.mean([count_iou(pred[i], y[i]) for i in range(len(y))])
    assert not np.isclose(got["iou"], per_sample_mean)  # the two definitions differ on this data
    # vis40: cells of token-1 vehicles are ignored (neither TP, FP nor FN).
    low = vis.numpy() == 1
    assert low.any()
    assert np.isclose(got["iou_vis40"], count_iou(pred, y, ignore=low))
    # distance bands ignore cells outside the band.
    dist = np.broadcast_to(GRID.distances(), y.shape)
    for lo, hi in [(0, 2), (2, 10)]:
        outside = (dist < lo) | (dist >= hi)
        assert np.isclose(got[band_name(lo, hi)], count_iou(pred, y, ignore=outside))


def test_iou_multi_task_headline_is_first_task():
    logits, bev, vis = random_split(1)
    both = torch.cat([bev, 1 - bev], dim=1)
    metric = BevIoU(["vehicle", "drivable"], torch.from_numpy(GRID.distances()))
    metric.update(torch.cat([logits, -logits], 1), both, vis)
    got = metric.compute()
    assert got["iou"] == got["iou_vehicle"]
    pred_d = (torch.sigmoid(-logits) > 0.5).numpy()[:, 0]
    assert np.isclose(got["iou_drivable"], count_iou(pred_d, (1 - bev).numpy()[:, 0] > 0))


def test_perfect_and_empty_predictions():
    _, bev, vis = random_split(2)
    metric = BevIoU(["vehicle"], torch.from_numpy(GRID.distances()))
    metric.update(bev * 20 - 10, bev, vis)
    assert metric.compute()["iou"] == 1.0
    metric.reset()
    metric.update(torch.full_like(bev, -10.0), bev, vis)
    assert metric.compute()["iou"] == 0.0
