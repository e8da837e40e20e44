"""Pictures of samples and predictions (numpy + OpenCV only; used by data tools and training).

BEV arrays are indexed [i, j] with i along +x (forward) and j along +y (left); pictures show
forward up and left on the left, so a BEV array is flipped on both axes for display.
"""

from __future__ import annotations

import cv2
import numpy as np

# Physical arrangement of the nuScenes rig for mosaics: front row, then back row.
MOSAIC_LAYOUT = (
    ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"),
    ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"),
)


def bev_for_display(bev: np.ndarray) -> np.ndarray:
    """[X, Y] (i forward, j left) -> [X, Y] image rows top = far forward, columns left = +y."""
    return np.ascontiguousarray(np.asarray(bev)[::-1, ::-1])


def camera_mosaic(images_rgb, cameras) -> np.ndarray:
    """Tile camera images [C][H, W, 3] uint8 in the rig's physical arrangement (2 x 3)."""
    by_name = dict(zip(cameras, images_rgb))
    h, w = images_rgb[0].shape[:2]
    blank = np.zeros((h, w, 3), np.uint8)
    rows = []
    for row in MOSAIC_LAYOUT:
        tiles = [by_name.get(name, blank) for name in row]
        rows.append(np.concatenate(tiles, axis=1))
    extra = [img for name, img in by_name.items() if not any(name in r for r in MOSAIC_LAYOUT)]
    if extra:  # cameras of other rigs: one more row
        extra = (extra + [blank] * 3)[:3]
        rows.append(np.concatenate(extra, axis=1))
    return np.concatenate(rows, axis=0)


def colourise(mask: np.ndarray, colour=(255, 255, 255)) -> np.ndarray:
    """[X, Y] float in [0, 1] -> [X, Y, 3] uint8, displayed forward-up."""
    m = bev_for_display(np.clip(np.asarray(mask, dtype=np.float32), 0, 1))
    return (m[..., None] * np.asarray(colour, np.float32)).astype(np.uint8)


def with_ego_marker(img: np.ndarray) -> np.ndarray:
    """Draw a small red ego marker at the grid centre of a displayed BEV image."""
    out = img.copy()
    h, w = out.shape[:2]
    cv2.circle(out, (w // 2, h // 2), max(1, min(h, w) // 50), (255, 0, 0), -1)
    return out


TASK_COLOURS = {"vehicle": (80, 200, 255), "drivable": (120, 230, 120)}
PREDICTION_COLOUR = (255, 180, 60)
TITLE_HEIGHT = 18  # px of the title strip above each panel
SEPARATOR = 4  # px of white between panels


def titled(img: np.ndarray, title: str) -> np.ndarray:
    """A black strip with `title` in white above an RGB uint8 picture."""
    strip = np.zeros((TITLE_HEIGHT, img.shape[1], 3), np.uint8)
    cv2.putText(strip, title, (3, TITLE_HEIGHT - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return np.concatenate([strip, img], axis=0)


def fit_height(img: np.ndarray, height: int) -> np.ndarray:
    scale = height / img.shape[0]
    return cv2.resize(img, (max(1, int(round(img.shape[1] * scale))), height), interpolation=cv2.INTER_NEAREST)


def example_panels(images_rgb, cameras, targets: np.ndarray, probs: np.ndarray, tasks,
                   sample_ious=None, height: int = 200) -> list[tuple[str, np.ndarray]]:
    """(title, picture) of each panel: the cameras, then ground truth and prediction per task.

    targets, probs: [T, X, Y]; sample_ious: the IoU of this sample per task (or None).
    Every picture is RGB uint8, `height` px high, BEV panels forward-up with the ego marked.
    """
    panels = [("cameras", fit_height(camera_mosaic(images_rgb, cameras), height))]
    for t, task in enumerate(tasks):
        colour = TASK_COLOURS.get(task, (255, 255, 255))
        iou = "" if sample_ious is None else f" (IoU {sample_ious[t]:.3f})"
        panels.append((f"ground truth: {task}", fit_height(with_ego_marker(colourise(targets[t], colour)), height)))
        panels.append((f"prediction: {task}{iou}",
                       fit_height(with_ego_marker(colourise(probs[t], PREDICTION_COLOUR)), height)))
    return panels


def example_image(images_rgb, cameras, targets: np.ndarray, probs: np.ndarray, tasks,
                  header: str = "", sample_ious=None, height: int = 200) -> np.ndarray:
    """Cameras | ground truth, prediction of every task, titled, under a `header` line: one
    RGB uint8 picture (W&B val/bev_examples and the PNGs of runs without W&B).

    targets, probs: [T, X, Y]; see example_panels.
    """
    panels = [titled(img, title) for title, img in
              example_panels(images_rgb, cameras, targets, probs, tasks, sample_ious, height)]
    sep = np.full((panels[0].shape[0], SEPARATOR, 3), 255, np.uint8)
    row = np.concatenate([part for p in panels for part in (p, sep)][:-1], axis=1)
    return titled(row, header) if header else row
