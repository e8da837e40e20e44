"""Rig changes at evaluation time: drop cameras, perturb the calibration the model is given.

A Condition names one change (rig_transfer.yaml's `conditions`); PerturbedRig applies the
camera part of it to a dataset.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch.utils.data import Dataset

from lara.geometry import rotation_x, rotation_y, rotation_z


def kept_camera_indices(cameras, drop=(), noise_deg: float = 0.0) -> list[int]:
    """Indices of the cameras left after dropping `drop`; checks both arguments."""
    cameras = tuple(cameras)
    unknown = [c for c in drop if c not in cameras]
    if unknown:
        raise ValueError(f"eval.drop_cameras: unknown camera(s) {unknown}; the rig has {list(cameras)}")
    keep = [i for i, c in enumerate(cameras) if c not in set(drop)]
    if not keep:
        raise ValueError("eval.drop_cameras would drop every camera")
    if noise_deg < 0:
        raise ValueError(f"eval.extrinsic_noise_deg must be >= 0, got {noise_deg}")
    return keep


class PerturbedRig(Dataset):
    """Wraps a contract dataset: removes `drop` cameras and rotates each remaining camera's
    cam_to_ego by a random yaw / pitch / roll of std `noise_deg` (fixed per sample and seed).

    Labels are untouched: the model sees a calibration that is wrong by the noise, as with a
    car whose cameras moved.
    """

    def __init__(self, dataset, cameras, drop=(), noise_deg: float = 0.0, seed: int = 0):
        cameras = tuple(cameras)
        self.keep = kept_camera_indices(cameras, drop, noise_deg)
        self.cameras = tuple(cameras[i] for i in self.keep)
        self.dataset, self.noise_deg, self.seed = dataset, float(noise_deg), int(seed)

    def __len__(self):
        return len(self.dataset)

    def __getitem__(self, index):
        sample = dict(self.dataset[index])
        keep = torch.tensor(self.keep)
        for key in ("images", "intrinsics", "cam_to_ego"):
            sample[key] = sample[key][keep]
        if self.noise_deg > 0:
            rng = np.random.default_rng([self.seed, index])
            c2e = sample["cam_to_ego"].clone()
            for c in range(c2e.shape[0]):
                yaw, pitch, roll = np.radians(rng.normal(0.0, self.noise_deg, size=3))
                delta = rotation_z(yaw) @ rotation_y(pitch) @ rotation_x(roll)
                c2e[c, :3, :3] = torch.as_tensor(delta, dtype=c2e.dtype) @ c2e[c, :3, :3]
            sample["cam_to_ego"] = c2e
        return sample


CONDITION_KEYS = ("about", "data", "drop_cameras", "extrinsic_noise_deg")


@dataclass(frozen=True)
class Condition:
    name: str
    about: str = ""
    data: dict = field(default_factory=dict)
    drop_cameras: tuple[str, ...] = ()
    extrinsic_noise_deg: float = 0.0

    def spec(self) -> dict:
        """What results.json records, to tell a finished evaluation from a changed condition."""
        d = asdict(self)
        d["drop_cameras"] = list(self.drop_cameras)
        return d


def parse_conditions(conditions: dict) -> list[Condition]:
    """{name: {data, drop_cameras, extrinsic_noise_deg, about}} -> [Condition], in the given order."""
    if not conditions:
        raise ValueError("conditions is empty: name at least one (see conf/rig_transfer.yaml)")
    out = []
    for name, spec in conditions.items():
        spec = dict(spec or {})
        unknown = sorted(set(spec) - set(CONDITION_KEYS))
        if unknown:
            raise ValueError(f"conditions.{name}: unknown key(s) {unknown}; a condition has {list(CONDITION_KEYS)}")
        noise = float(spec.get("extrinsic_noise_deg", 0.0))
        if noise < 0:
            raise ValueError(f"conditions.{name}.extrinsic_noise_deg must be >= 0, got {noise}")
        out.append(
            Condition(
                name=str(name),
                about=str(spec.get("about", "")),
                data=dict(spec.get("data") or {}),
                drop_cameras=tuple(spec.get("drop_cameras") or ()),
                extrinsic_noise_deg=noise,
            )
        )
    return out
