"""A small reader of the nuScenes JSON schema (only what the label cache needs).

Why not the devkit: `nuscenes-devkit` 1.2.0 pins numpy < 2 (this project runs numpy 2), pulls
matplotlib, scikit-learn, pycocotools, shapely and friends, and `NuScenes()` insists on all 13
tables. The schema itself is plain JSON lists of records keyed by `token`; reading the nine
tables we use is a few lines (measurements in docs/nuscenes.md, "Why no devkit").

Only the prepare step uses this module: training reads the label cache and the images.
"""

from __future__ import annotations

import gc
import json
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lara.data.nuscenes.splits import VERSION_SPLITS
from lara.geometry import quaternion_to_matrix, rigid_transform

# Tables the label cache needs; the others (attribute, lidarseg, ...) are never read.
TABLES = (
    "scene",
    "sample",
    "sample_data",
    "calibrated_sensor",
    "sensor",
    "ego_pose",
    "log",
    "map",
    "sample_annotation",
    "instance",
    "category",
)


def check_dataroot(dataroot, version: str, tables: bool = True) -> Path:
    """The `<dataroot>/<version>` table folder, or a clear error naming what is missing.

    With tables=False only the dataroot and the version are checked: training needs the images
    and the label cache, not the tables.
    """
    if dataroot is None or str(dataroot) in ("", "???"):
        raise ValueError("data.dataroot is not set: pass data.dataroot=/path/to/nuscenes")
    if version not in VERSION_SPLITS:
        raise ValueError(f"data.version={version!r} is unknown; known versions: {sorted(VERSION_SPLITS)}")
    root = Path(dataroot)
    if not root.is_dir():
        raise FileNotFoundError(f"data.dataroot={root} does not exist or is not a folder")
    folder = root / version
    if tables and not folder.is_dir():
        raise FileNotFoundError(f"no table folder {folder} for data.version={version!r} under data.dataroot={root}")
    return folder


def load_table(tables_dir: Path, name: str) -> list[dict]:
    path = Path(tables_dir) / f"{name}.json"
    if not path.is_file():
        raise FileNotFoundError(f"nuScenes table {name!r} is missing: {path}")
    try:
        with open(path) as fh:
            records = json.load(fh)
    except json.JSONDecodeError as err:
        raise ValueError(f"nuScenes table {path} is not valid JSON: {err}") from err
    if not isinstance(records, list):
        raise ValueError(f"nuScenes table {path} must be a JSON list of records, got {type(records).__name__}")
    return records


@contextmanager
def gc_paused():
    """Pause the cyclic GC: while json builds millions of small dicts (no cycles) it would rescan
    every object of the process (torch, Lightning) again and again."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def by_token(records: list[dict]) -> dict[str, dict]:
    return {r["token"]: r for r in records}


@dataclass(frozen=True)
class CameraRecord:
    """One keyframe image with its calibration (everything a training sample needs)."""

    channel: str
    filename: str  # relative to the dataroot
    height: int
    width: int
    intrinsics: np.ndarray  # [3, 3] of the original image
    cam_to_ego: np.ndarray  # [4, 4] from calibrated_sensor (camera -> ego at the image's timestamp)


@dataclass(frozen=True)
class Box:
    """One annotation in global coordinates (nuScenes: size = width, length, height)."""

    category: str
    translation: np.ndarray  # [3] metres, global
    size: np.ndarray  # [3] (w, l, h) metres
    rotation: np.ndarray  # [4] quaternion w, x, y, z
    visibility: int  # token 1..4


@dataclass(frozen=True)
class SampleRecord:
    token: str
    scene: str
    timestamp: int
    location: str
    map_filename: str | None  # the v1.0 semantic-prior mask, relative to the dataroot
    ego_to_global: np.ndarray  # [4, 4] ego pose of the keyframe's LIDAR_TOP sample_data
    cameras: dict[str, CameraRecord]


class NuScenesTables:
    """The tables of one nuScenes release, indexed for the label cache.

    `samples()` yields every keyframe that has the LIDAR_TOP record (the label frame) and all
    requested cameras; `skipped` counts the others (v1.0-mini copies often lack sample_data).
    """

    def __init__(self, dataroot, version: str):
        self.dataroot = Path(dataroot)
        self.version = version
        self.tables_dir = check_dataroot(dataroot, version)
        with gc_paused():
            self._index_tables()
        self.skipped = 0

    def _index_tables(self) -> None:
        t = {name: load_table(self.tables_dir, name) for name in TABLES}
        self.scenes = by_token(t["scene"])
        self.sample_list = t["sample"]
        self.calibrated = by_token(t["calibrated_sensor"])
        self.sensors = by_token(t["sensor"])
        self.ego_poses = by_token(t["ego_pose"])
        self.logs = by_token(t["log"])
        self.instances = by_token(t["instance"])
        self.categories = by_token(t["category"])
        # log token -> map filename (the v1.0 semantic prior masks)
        self.map_of_log = {log: m["filename"] for m in t["map"] for log in m.get("log_tokens", [])}
        # Keyframe sample_data only, grouped by sample: sweeps are most of the table and unused.
        self.keyframe_data: dict[str, dict[str, dict]] = {}
        for sd in t["sample_data"]:
            if not sd.get("is_key_frame", False):
                continue
            channel = self.sensors[self.calibrated[sd["calibrated_sensor_token"]]["sensor_token"]]["channel"]
            self.keyframe_data.setdefault(sd["sample_token"], {})[channel] = sd
        self.annotations: dict[str, list[dict]] = {}
        for ann in t["sample_annotation"]:
            self.annotations.setdefault(ann["sample_token"], []).append(ann)

    def samples(self, cameras, scene_names=None):
        """Yield SampleRecord for every complete keyframe (optionally only of `scene_names`)."""
        wanted = None if scene_names is None else set(scene_names)
        self.skipped = 0
        for sample in self.sample_list:
            scene = self.scenes[sample["scene_token"]]
            if wanted is not None and scene["name"] not in wanted:
                continue
            data = self.keyframe_data.get(sample["token"], {})
            if "LIDAR_TOP" not in data or any(c not in data for c in cameras):
                self.skipped += 1
                continue
            yield self._record(sample, scene, data, cameras)

    def _record(self, sample, scene, data, cameras) -> SampleRecord:
        lidar_pose = self.ego_poses[data["LIDAR_TOP"]["ego_pose_token"]]
        log = self.logs[scene["log_token"]]
        cams = {}
        for channel in cameras:
            sd = data[channel]
            calib = self.calibrated[sd["calibrated_sensor_token"]]
            k = np.asarray(calib["camera_intrinsic"], dtype=np.float64)
            if k.shape != (3, 3):
                raise ValueError(
                    f"calibrated_sensor {calib['token']} of {channel} has camera_intrinsic of shape {k.shape}, expected (3, 3)"
                )
            cams[channel] = CameraRecord(
                channel=channel,
                filename=sd["filename"],
                height=int(sd["height"]),
                width=int(sd["width"]),
                intrinsics=k,
                cam_to_ego=rigid_transform(quaternion_to_matrix(calib["rotation"]), calib["translation"]),
            )
        return SampleRecord(
            token=sample["token"],
            scene=scene["name"],
            timestamp=int(sample["timestamp"]),
            location=log["location"],
            map_filename=self.map_of_log.get(log["token"]),
            ego_to_global=rigid_transform(quaternion_to_matrix(lidar_pose["rotation"]), lidar_pose["translation"]),
            cameras=cams,
        )

    def boxes(self, sample_token: str) -> list[Box]:
        out = []
        for ann in self.annotations.get(sample_token, []):
            category = self.categories[self.instances[ann["instance_token"]]["category_token"]]["name"]
            vis = str(ann.get("visibility_token", ""))
            if vis not in ("1", "2", "3", "4"):
                raise ValueError(f"sample_annotation {ann['token']} has visibility_token {vis!r}, expected '1'..'4'")
            out.append(
                Box(
                    category=category,
                    translation=np.asarray(ann["translation"], dtype=np.float64),
                    size=np.asarray(ann["size"], dtype=np.float64),
                    rotation=np.asarray(ann["rotation"], dtype=np.float64),
                    visibility=int(vis),
                )
            )
        return out
