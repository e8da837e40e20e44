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
        self.dataroot = Path(dataroot)
        self.cache_dir = Path(cache_dir)
        self.grid = grid
        self.tasks = tuple(tasks)
        self.cameras = tuple(cameras) if cameras is not None else tuple(c["channel"] for c in records[0]["cameras"])
        self.image_size = tuple(image_size)
        self.min_visibility = int(min_visibility)
        self.image_method = image_method
        # Compact per-split arrays rather than the index's nested dicts: forked workers touch
        # Python objects (refcounts) and would each copy them.
        n, c = len(records), len(self.cameras)
        self.tokens = [r["token"] for r in records]
        self.labels = [r["label"] for r in records]
        self.filenames = [[""] * c for _ in range(n)]
        self.source_hw = np.zeros((n, c, 2), dtype=np.int64)
        intrinsics = np.zeros((n, c, 3, 3))
        self.cam_to_ego = np.zeros((n, c, 4, 4), dtype=np.float32)
        for i, rec in enumerate(records):
            by_channel = {cam["channel"]: cam for cam in rec["cameras"]}
            for j, channel in enumerate(self.cameras):
                cam = by_channel[channel]
                self.filenames[i][j] = cam["filename"]
                self.source_hw[i, j] = cam["hw"]
                intrinsics[i, j] = cam["intrinsics"]
                self.cam_to_ego[i, j] = cam["cam_to_ego"]
        # K of the images exactly as given (after resize + crop), [N, C, 3, 3].
        self.intrinsics = np.zeros((n, c, 3, 3), dtype=np.float32)
        for i in range(n):
            for j in range(c):
                op = resize_crop_for(tuple(self.source_hw[i, j]), self.image_size)
                self.intrinsics[i, j] = adjust_intrinsics(intrinsics[i, j], op)

    def __len__(self) -> int:
        return len(self.tokens)

    def __getitem__(self, idx: int) -> dict:
        images = []
        for j in range(len(self.cameras)):
            source_hw = tuple(int(v) for v in self.source_hw[idx, j])
            rgb = load_image(self.dataroot / self.filenames[idx][j], source_hw, self.image_size, self.image_method)
            images.append(normalise_image(rgb))  # [3, H, W]
        labels = read_labels(self.cache_dir / self.labels[idx], self.grid.shape, self.tasks)
        channels = []
        for task in self.tasks:
            if task == "vehicle":
                channels.append(labels["vehicle"][self.min_visibility - 1])
            else:
                channels.append(labels["drivable"])
        return {
            "images": torch.from_numpy(np.stack(images)),  # [C, 3, H, W]
            "intrinsics": torch.from_numpy(self.intrinsics[idx].copy()),  # [C, 3, 3]
            "cam_to_ego": torch.from_numpy(self.cam_to_ego[idx].copy()),  # [C, 4, 4]
            "bev": torch.from_numpy(np.stack(channels).astype(np.float32)),  # [T, X, Y]
            "visibility": torch.from_numpy(np.ascontiguousarray(labels["visibility"])),  # [X, Y] uint8
            "token": self.tokens[idx],
        }
