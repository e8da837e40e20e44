"""BEV labels of a rendered scene: nuScenes visibility tokens, vehicle mask, drivable area.

All rasterisation goes through lara.data.bev, the one rasteriser the nuScenes pipeline uses too.
"""

from __future__ import annotations

import numpy as np

from lara.data.bev import BoxLabel, rasterise_polygons, vehicle_labels, visibility_token
from lara.data.simscenes.renderer import Rendering
from lara.data.simscenes.scene import Scene
from lara.geometry import BevGrid


def visibility_tokens(rendering: Rendering) -> np.ndarray:
    """nuScenes token (1..4) per object: visible / unoccluded pixels over all cameras.

    An object with no pixel in any image (hidden, out of view, or too small) gets token 1.
    Only meaningful for the objects the renderer counted unoccluded pixels for (vehicles by default).
    """
    tokens = np.ones(len(rendering.visible_pixels), dtype=np.uint8)
    for k, (seen, full) in enumerate(zip(rendering.visible_pixels, rendering.unoccluded_pixels)):
        if full > 0 and seen > 0:
            tokens[k] = visibility_token(min(seen / full, 1.0))
    return tokens


def scene_labels(scene: Scene, tokens: np.ndarray, grid: BevGrid, min_visibility: int = 1, box_raster: str = "centre"):
    """(vehicle [X, Y] uint8, drivable [X, Y] uint8, visibility [X, Y] uint8) of a scene in the ego frame.

    Vehicle boxes and the visibility map follow `box_raster` (lara.data.bev); the drivable area
    always the cell-centre rule."""
    boxes = [BoxLabel(obj.footprint(), int(tokens[k])) for k, obj in enumerate(scene.objects) if obj.vehicle]
    vehicle, visibility = vehicle_labels(boxes, grid, min_visibility, box_raster)
    drivable = rasterise_polygons(scene.drivable, grid)
    return vehicle, drivable, visibility
