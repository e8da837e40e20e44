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
    """Items of the batch contract for `records` of a cache index (see lara.data.nuscenes.cache).

    `calibrations` and `cached_cameras` are the index's; `cameras` picks and orders the cameras.
    """

    def __init__(
        self,
        records: list[dict],
        calibrations: list[dict],
        cached_cameras,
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
        self.cameras = tuple(cameras) if cameras is not None else tuple(cached_cameras)
        self.image_size = tuple(image_size)
        self.min_visibility = int(min_visibility)
        self.image_method = image_method
        columns = [list(cached_cameras).index(c) for c in self.cameras]
        # K of the images exactly as given (after resize + crop), one per distinct calibration.
        calib_k = np.stack(
            [adjust_intrinsics(np.asarray(c["intrinsics"]), resize_crop_for(tuple(c["hw"]), self.image_size)) for c in calibrations]
        ).astype(np.float32)  # [K, 3, 3]
        calib_e = np.stack([np.asarray(c["cam_to_ego"]) for c in calibrations]).astype(np.float32)  # [K, 4, 4]
        calib_hw = np.array([c["hw"] for c in calibrations], dtype=np.int64)  # [K, 2]
        # Compact per-split arrays rather than the index's nested lists: forked workers touch
        # Python objects (refcounts) and would each copy them.
        self.tokens = [r["token"] for r in records]
        self.labels = [r["label"] for r in records]
        self.filenames = [[r["cameras"][col][0] for col in columns] for r in records]
        calib = np.array([[r["cameras"][col][1] for col in columns] for r in records], dtype=np.int64)  # [N, C]
        self.intrinsics = calib_k[calib]  # [N, C, 3, 3]
        self.cam_to_ego = calib_e[calib]  # [N, C, 4, 4]
        self.source_hw = calib_hw[calib]  # [N, C, 2]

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
