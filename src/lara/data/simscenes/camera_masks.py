"""Per-camera vehicle masks of SimScenes: an image task that needs no BEV geometry.

The renderer's id buffer says which object each pixel shows (Rendering.ids, object index + 1,
0 for ground and sky); a pixel is a vehicle pixel when its object is a vehicle. The masks are
exact, include every vehicle whatever its visibility token, and are what the image shows
(occlusion included). Used to pretrain the image encoder (src/pretrain_encoder.py).
"""

from __future__ import annotations

import numpy as np

from lara.data.simscenes.dataset import SimScenes
from lara.data.simscenes.renderer import Rendering
from lara.data.simscenes.scene import Scene


def vehicle_masks(scene: Scene, rendering: Rendering) -> np.ndarray:
    """[C, H, W] bool: the pixels of each camera that show a vehicle."""
    is_vehicle = np.array([False] + [o.vehicle for o in scene.objects], dtype=bool)  # index = id
    return is_vehicle[rendering.ids]


def camera_mask_arrays(dataset: SimScenes, indices) -> tuple[np.ndarray, np.ndarray]:
    """Images [S, C, H, W, 3] uint8 and vehicle masks [S, C, H, W] bool of some samples of a split."""
    images, masks = [], []
    for i in indices:
        d = dataset.render_details(int(i))
        images.append(d["images"])
        masks.append(vehicle_masks(d["scene"], d["rendering"]))
    return np.stack(images), np.stack(masks)
