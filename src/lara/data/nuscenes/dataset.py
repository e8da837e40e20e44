"""nuScenes keyframes as samples of the batch contract (DESIGN.md), read from the label cache.

A worker holds only the index records of its split (scene, image files, K, cam_to_ego) and
reads one label file plus the camera JPEGs per item: the nuScenes tables are never loaded here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from lara.data.batch import normalise_image
from lara.data.nuscenes.cache import read_labels
from lara.data.nuscenes.images import load_image
from lara.geometry import BevGrid, adjust_intrinsics, resize_crop_for


class NuScenesDataset(Dataset):
    def __init__(
        self,
        records: list[dict],
        dataroot,
        cache_dir,
        grid: BevGrid,
        tasks=("vehicle",),
        cameras=None,
        image_size=(224, 480),
        min_visibility: int = 1,
        image_method: str = "cv2_reduced",
    ):
        if not 1 <= int(min_visibility) <= 4:
            raise ValueError(f"data.min_visibility must be a nuScenes visibility token 1..4, got {min_visibility}")
        self.records = records
        self.dataroot = Path(dataroot)
        self.cache_dir = Path(cache_dir)
        self.grid = grid
        self.tasks = tuple(tasks)
        self.cameras = tuple(cameras) if cameras is not None else tuple(c["channel"] for c in records[0]["cameras"])
        self.image_size = tuple(image_size)
        self.min_visibility = int(min_visibility)
        self.image_method = image_method

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, idx: int) -> dict:
        rec = self.records[idx]
        by_channel = {c["channel"]: c for c in rec["cameras"]}
        images, intrinsics, cam_to_ego = [], [], []
        for channel in self.cameras:
            cam = by_channel[channel]
            source_hw = tuple(cam["hw"])
            rgb = load_image(self.dataroot / cam["filename"], source_hw, self.image_size, self.image_method)
            images.append(normalise_image(rgb))  # [3, H, W]
            k = adjust_intrinsics(np.asarray(cam["intrinsics"]), resize_crop_for(source_hw, self.image_size))
            intrinsics.append(k)
            cam_to_ego.append(np.asarray(cam["cam_to_ego"]))
        labels = read_labels(self.cache_dir / rec["label"], self.grid.shape, self.tasks)
        channels = []
        for task in self.tasks:
            if task == "vehicle":
                channels.append(labels["vehicle"][self.min_visibility - 1])
            else:
                channels.append(labels["drivable"])
        return {
            "images": torch.from_numpy(np.stack(images)),  # [C, 3, H, W]
            "intrinsics": torch.from_numpy(np.stack(intrinsics).astype(np.float32)),  # [C, 3, 3]
            "cam_to_ego": torch.from_numpy(np.stack(cam_to_ego).astype(np.float32)),  # [C, 4, 4]
            "bev": torch.from_numpy(np.stack(channels).astype(np.float32)),  # [T, X, Y]
            "visibility": torch.from_numpy(np.ascontiguousarray(labels["visibility"])),  # [X, Y] uint8
            "token": rec["token"],
        }
