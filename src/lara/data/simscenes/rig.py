"""Camera rigs for SimScenes: the nuScenes rig of REFERENCE.md and variants for robustness studies.

A rig is described at the nuScenes sensor resolution (1600 x 900); `rig_cameras` scales the
intrinsics to the rendered H x W with the nuScenes resize-to-width-then-crop-the-top semantics
(lara.geometry.resize_crop_for), so a SimScenes image of H x W corresponds to a nuScenes image
resized and cropped to H x W.

Rigs (`rig=` in the dataset / config):
- "nuscenes":    the 6 cameras of REFERENCE.md, nuScenes order (lara.data.batch.NUSCENES_CAMERAS).
- "five_camera": the nuScenes rig without CAM_BACK (a rear blind spot), 5 cameras.
- "raised":      the nuScenes rig 0.6 m higher (a van / SUV mount), pitched 2 degrees down.
- "shifted":     the nuScenes rig moved 0.5 m forward and 0.2 m left (another car's layout).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lara.data.batch import NUSCENES_CAMERAS
from lara.geometry import adjust_intrinsics, camera_rotation, resize_crop_for, rigid_transform

SOURCE_HW = (900, 1600)  # nuScenes camera resolution the rig is calibrated at


@dataclass(frozen=True)
class CameraSpec:
    """One camera mount: sensor -> ego pose (metres, degrees) and pinhole intrinsics at SOURCE_HW."""

    name: str
    translation: tuple[float, float, float]
    yaw: float
    pitch: float
    roll: float
    focal: float  # fx = fy (pixels at 1600 x 900)
    cx: float
    cy: float


# REFERENCE.md: one real nuScenes calibration.
_NUSCENES = {
    "CAM_FRONT": CameraSpec("CAM_FRONT", (1.701, 0.016, 1.511), 0.3, -0.3, 0.1, 1266.4, 816.3, 491.5),
    "CAM_FRONT_LEFT": CameraSpec("CAM_FRONT_LEFT", (1.524, 0.495, 1.509), 55.2, 0.1, -0.1, 1272.6, 826.6, 479.8),
    "CAM_FRONT_RIGHT": CameraSpec("CAM_FRONT_RIGHT", (1.551, -0.493, 1.496), -56.4, -0.8, -0.5, 1260.8, 808.0, 495.3),
    "CAM_BACK_LEFT": CameraSpec("CAM_BACK_LEFT", (1.036, 0.485, 1.591), 108.6, -0.9, 0.2, 1256.7, 792.1, 492.8),
    "CAM_BACK_RIGHT": CameraSpec("CAM_BACK_RIGHT", (1.015, -0.481, 1.562), -110.8, -0.9, -0.6, 1259.5, 807.3, 501.2),
    "CAM_BACK": CameraSpec("CAM_BACK", (0.028, 0.003, 1.579), 179.9, 1.0, -0.2, 809.2, 829.2, 481.8),
}


def _moved(spec: CameraSpec, dx=0.0, dy=0.0, dz=0.0, dpitch=0.0) -> CameraSpec:
    t = spec.translation
    return CameraSpec(spec.name, (t[0] + dx, t[1] + dy, t[2] + dz), spec.yaw, spec.pitch + dpitch,
                      spec.roll, spec.focal, spec.cx, spec.cy)


RIGS: dict[str, tuple[CameraSpec, ...]] = {
    "nuscenes": tuple(_NUSCENES[n] for n in NUSCENES_CAMERAS),
    "five_camera": tuple(_NUSCENES[n] for n in NUSCENES_CAMERAS if n != "CAM_BACK"),
    "raised": tuple(_moved(_NUSCENES[n], dz=0.6, dpitch=2.0) for n in NUSCENES_CAMERAS),
    "shifted": tuple(_moved(_NUSCENES[n], dx=0.5, dy=0.2) for n in NUSCENES_CAMERAS),
}


def rig_specs(rig: str, cameras=None) -> tuple[CameraSpec, ...]:
    """The camera mounts of a named rig, optionally restricted to (and ordered as) `cameras`."""
    if rig not in RIGS:
        raise ValueError(f"unknown rig {rig!r}; choose one of {sorted(RIGS)}")
    specs = RIGS[rig]
    if cameras is None:
        return specs
    cameras = tuple(cameras)
    if not cameras:
        raise ValueError(f"cameras is empty: at least one camera of rig {rig!r} is needed")
    by_name = {s.name: s for s in specs}
    unknown = [c for c in cameras if c not in by_name]
    if unknown:
        raise ValueError(f"cameras {unknown} are not in rig {rig!r} (it has {list(by_name)})")
    return tuple(by_name[c] for c in cameras)


@dataclass(frozen=True)
class Jitter:
    """Per-scene calibration noise: standard deviations in degrees and centimetres."""

    rotation_deg: float = 0.5
    translation_cm: float = 2.0


def rig_cameras(specs, image_hw, rng: np.random.Generator | None = None, jitter: Jitter | None = None):
    """Intrinsics [C, 3, 3] for H x W images and cam_to_ego [C, 4, 4] of a rig (float64).

    With `rng` and `jitter`, each camera's yaw/pitch/roll and translation get Gaussian noise,
    as real cars differ a little from their nominal calibration.
    """
    op = resize_crop_for(SOURCE_HW, tuple(image_hw))
    intrinsics, cam_to_ego = [], []
    for spec in specs:
        angles = np.array([spec.yaw, spec.pitch, spec.roll])
        t = np.array(spec.translation)
        if rng is not None and jitter is not None:
            angles = angles + rng.normal(0.0, jitter.rotation_deg, 3)
            t = t + rng.normal(0.0, jitter.translation_cm / 100.0, 3)
        k = np.array([[spec.focal, 0.0, spec.cx], [0.0, spec.focal, spec.cy], [0.0, 0.0, 1.0]])
        intrinsics.append(adjust_intrinsics(k, op))
        cam_to_ego.append(rigid_transform(camera_rotation(*angles), t))
    return np.stack(intrinsics), np.stack(cam_to_ego)
