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


def example_image(images_rgb, cameras, target: np.ndarray, prob: np.ndarray, height: int = 200) -> np.ndarray:
    """Cameras mosaic | ground truth | prediction, one RGB uint8 picture (for W&B and PNGs).

    target, prob: [X, Y] for one task.
    """
    mosaic = camera_mosaic(images_rgb, cameras)

    def fit(img):
        scale = height / img.shape[0]
        return cv2.resize(img, (max(1, int(round(img.shape[1] * scale))), height), interpolation=cv2.INTER_NEAREST)

    gt = with_ego_marker(colourise(target, (80, 200, 255)))
    pr = with_ego_marker(colourise(prob, (255, 180, 60)))
    sep = np.full((height, 4, 3), 255, np.uint8)
    return np.concatenate([fit(mosaic), sep, fit(gt), sep, fit(pr)], axis=1)
