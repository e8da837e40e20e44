"""The batch contract shared by every dataset (DESIGN.md), and a checker for it."""

from __future__ import annotations

import numpy as np
import torch

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)

# Camera order used by every pipeline (REFERENCE.md).
NUSCENES_CAMERAS = (
    "CAM_FRONT_LEFT",
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_LEFT",
    "CAM_BACK",
    "CAM_BACK_RIGHT",
)

TASKS = ("vehicle", "drivable")


def normalise_image(rgb_uint8: np.ndarray) -> np.ndarray:
    """[H, W, 3] uint8 RGB -> [3, H, W] float32, ImageNet-normalised."""
    x = rgb_uint8.astype(np.float32) / 255.0
    x = (x - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def denormalise_image(chw: torch.Tensor | np.ndarray) -> np.ndarray:
    """[3, H, W] ImageNet-normalised -> [H, W, 3] uint8 RGB (for plots)."""
    x = np.asarray(chw, dtype=np.float32).transpose(1, 2, 0) * IMAGENET_STD + IMAGENET_MEAN
    return (np.clip(x, 0, 1) * 255).astype(np.uint8)


def check_tasks(tasks) -> tuple[str, ...]:
    tasks = tuple(tasks)
    unknown = [t for t in tasks if t not in TASKS]
    if not tasks or unknown:
        raise ValueError(f"data.tasks must be a non-empty subset of {list(TASKS)}, got {list(tasks)}")
    return tasks


def check_sample(sample: dict, num_cameras: int | None = None, image_hw=None, grid_shape=None, num_tasks=None) -> None:
    """Raise ValueError naming the key when a sample breaks the contract."""
    required = ("images", "intrinsics", "cam_to_ego", "bev", "visibility", "token")
    missing = [k for k in required if k not in sample]
    if missing:
        raise ValueError(f"sample is missing keys {missing}")
    images = sample["images"]
    c = images.shape[0]
    if images.ndim != 4 or images.shape[1] != 3 or images.dtype != torch.float32:
        raise ValueError(f"images must be [C, 3, H, W] float32, got {tuple(images.shape)} {images.dtype}")
    if num_cameras is not None and c != num_cameras:
        raise ValueError(f"images has {c} cameras, expected {num_cameras}")
    if image_hw is not None and tuple(images.shape[2:]) != tuple(image_hw):
        raise ValueError(f"images are {tuple(images.shape[2:])}, expected {tuple(image_hw)}")
    if tuple(sample["intrinsics"].shape) != (c, 3, 3):
        raise ValueError(f"intrinsics must be [{c}, 3, 3], got {tuple(sample['intrinsics'].shape)}")
    if tuple(sample["cam_to_ego"].shape) != (c, 4, 4):
        raise ValueError(f"cam_to_ego must be [{c}, 4, 4], got {tuple(sample['cam_to_ego'].shape)}")
    bev = sample["bev"]
    if bev.ndim != 3 or bev.dtype != torch.float32:
        raise ValueError(f"bev must be [T, X, Y] float32, got {tuple(bev.shape)} {bev.dtype}")
    if grid_shape is not None and tuple(bev.shape[1:]) != tuple(grid_shape):
        raise ValueError(f"bev grid is {tuple(bev.shape[1:])}, expected {tuple(grid_shape)}")
    if num_tasks is not None and bev.shape[0] != num_tasks:
        raise ValueError(f"bev has {bev.shape[0]} task channels, expected {num_tasks}")
    vis = sample["visibility"]
    if tuple(vis.shape) != tuple(bev.shape[1:]) or vis.dtype != torch.uint8:
        raise ValueError(f"visibility must be [X, Y] uint8 like bev, got {tuple(vis.shape)} {vis.dtype}")
    if not isinstance(sample["token"], str):
        raise ValueError("token must be a str")
