"""A deliberately wrong rig calibration, for the checks that only the embeddings carry calibration."""

from __future__ import annotations

import numpy as np
import torch

from lara.data.simscenes.rig import rig_cameras, rig_specs
from lara.geometry import camera_rotation, rigid_transform


def wrong_calibration(intrinsics, cam_to_ego, seed=0):
    """Every camera turned by tens of degrees, moved by a metre, and its focal length halved."""
    rng = np.random.default_rng(seed)
    wrong_k, wrong_e = intrinsics.copy(), cam_to_ego.copy()
    for c in range(len(intrinsics)):
        wrong_e[c] = rigid_transform(camera_rotation(*rng.uniform(-40, 40, 3)) @ cam_to_ego[c, :3, :3],
                                     cam_to_ego[c, :3, 3] + rng.uniform(-1, 1, 3))
        wrong_k[c, :2, :2] *= 0.5
    return wrong_k, wrong_e


def outputs_with_right_and_wrong_calibration(model, image_hw, batch=2):
    """(logits, logits) of one eval-mode model on random images with the nuScenes rig and a wrong one."""
    intrinsics, cam_to_ego = rig_cameras(rig_specs("nuscenes"), image_hw)
    wrong_k, wrong_e = wrong_calibration(intrinsics, cam_to_ego)
    images = torch.randn(batch, 6, 3, *image_hw)

    def run(k, e):
        with torch.no_grad():
            k = torch.tensor(k, dtype=torch.float32).expand(batch, -1, -1, -1)
            e = torch.tensor(e, dtype=torch.float32).expand(batch, -1, -1, -1)
            return model(images, k, e)

    return run(intrinsics, cam_to_ego), run(wrong_k, wrong_e)
