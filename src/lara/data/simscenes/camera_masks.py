"""Per-camera vehicle masks of SimScenes: an image task that needs no BEV geometry.

The renderer's id buffer says which object each pixel shows (Rendering.ids, object index + 1,
0 for ground and sky); a pixel is a vehicle pixel when its object is a vehicle. The masks are
exact, include every vehicle whatever its visibility token, and are what the image shows
(occlusion included). Used, with the depth of each pixel for the vehicle_masks_depth task, to
pretrain the image encoder (src/pretrain_encoder.py).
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


def camera_mask_arrays(dataset: SimScenes, indices, depth: bool = False):
    """Images [S, C, H, W, 3] uint8, vehicle masks [S, C, H, W] bool and, with `depth`, the depth of
    each pixel [S, C, H, W] float32 (m, camera z; inf = sky; Rendering.depth), else None, of some
    samples of a split."""
    images, masks, depths = [], [], []
    for i in indices:
        d = dataset.render_details(int(i), depth=depth)
        images.append(d["images"])
        masks.append(vehicle_masks(d["scene"], d["rendering"]))
        if depth:
            depths.append(d["rendering"].depth)
    return np.stack(images), np.stack(masks), np.stack(depths) if depth else None
