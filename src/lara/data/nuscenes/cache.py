"""The label cache: computed once from the nuScenes tables, read by training.

Layout of a cache folder:

    header.json          what the cache is for (written first; a resume must match it)
    labels/<token>.npz   per keyframe: vehicle planes [4, X, Y] bit-packed, visibility [X, Y] uint8,
                         drivable [X, Y] bit-packed (when prepared)
    index.json           header, the distinct calibrations (hw, K, cam_to_ego per camera), and one
                         record per keyframe: token, scene, timestamp, label file, and per camera
                         (in header["cameras"] order) [image file, calibration number];
                         written last: a cache without it is incomplete

Vehicle plane k-1 holds the vehicles with visibility token >= k, so `data.min_visibility` is a
load-time choice and one cache serves both the vis > 0 % and the vis > 40 % experiments.
Every file is written to a temporary name and renamed (os.replace) once complete, then read
back and compared, so an interruption never leaves a file that looks valid; running prepare
again resumes, reusing the label files that verify.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lara.atomic import atomic_write
from lara.atomic import write_json as atomic_json
from lara.data.batch import NUSCENES_CAMERAS
from lara.data.bev import check_box_raster
from lara.data.nuscenes.labels import DrivableSource, box_labels, label_frame, vehicle_planes
from lara.data.nuscenes.schema import NuScenesTables
from lara.geometry import BevGrid

CACHE_FORMAT = 2
INDEX = "index.json"
HEADER = "header.json"
LABELS = "labels"
# Settings that must be equal for a cache to be reused (tasks and cameras only need to be covered).
EXACT_KEYS = ("format", "version", "grid", "include_emergency", "label_frame", "box_raster")
# Value of a key that caches written before it existed hold implicitly.
IMPLICIT = {"box_raster": "centre"}


def make_header(version: str, grid: BevGrid, tasks, include_emergency: bool, cameras, box_raster: str) -> dict:
    return {
        "format": CACHE_FORMAT,
        "version": version,
        "grid": {k: float(getattr(grid, k)) for k in ("x_min", "x_max", "y_min", "y_max", "resolution")},
        "tasks": sorted(set(tasks) | {"vehicle"}),
        "include_emergency": bool(include_emergency),
        "cameras": list(cameras),
        "label_frame": "LIDAR_TOP ego pose, yaw only",
        "box_raster": check_box_raster(box_raster),
        "vehicle_planes": "plane k-1 = vehicles with visibility token >= k (k = 1..4)",
    }


def grid_slug(grid: BevGrid) -> str:
    return f"x{grid.x_min:g}_{grid.x_max:g}_y{grid.y_min:g}_{grid.y_max:g}_r{grid.resolution:g}"


def dataroot_slug(dataroot) -> str:
    """`<folder name>-<8 hex of the resolved path>`: one shared LARA_CACHE holds apart the caches of
    two dataroots of one version (a subset copy, a test's tables), and two spellings of one path
    (relative, through a symlink) find the same cache."""
    resolved = Path(dataroot).resolve()
    return f"{resolved.name}-{hashlib.sha1(str(resolved).encode()).hexdigest()[:8]}"


def default_cache_dir(dataroot, version: str, grid: BevGrid, include_emergency: bool, box_raster: str) -> Path:
    """$LARA_CACHE/<version>/<dataroot slug>/<grid>[-noemergency][-lss], or
    <dataroot>/lara_cache/<version>/<grid>... without LARA_CACHE.

    Caches of the two box rules live apart (caches from before the rule existed are "centre")."""
    suffix = ("" if include_emergency else "-noemergency") + ("" if box_raster == "centre" else f"-{box_raster}")
    shared = os.environ.get("LARA_CACHE")
    root = Path(shared) / version / dataroot_slug(dataroot) if shared else Path(dataroot) / "lara_cache" / version
    return root / (grid_slug(grid) + suffix)


class CacheMismatch(ValueError):
    """A cache made for other settings; `widenable` when prepare can add what is missing."""

    def __init__(self, message: str, widenable: bool):
        super().__init__(message)
        self.widenable = widenable


def header_mismatch(found: dict, wanted: dict) -> list[str]:
    """Human-readable differences that make a cache unusable for `wanted`."""
    problems = [
        f"{k}: cache has {found.get(k, IMPLICIT.get(k))!r}, wanted {wanted[k]!r}"
        for k in EXACT_KEYS
        if found.get(k, IMPLICIT.get(k)) != wanted[k]
    ]
    for k in ("tasks", "cameras"):
        missing = sorted(set(wanted[k]) - set(found.get(k, [])))
        if missing:
            problems.append(f"{k}: cache lacks {missing} (has {found.get(k)})")
    return problems


# ----------------------------------------------------------------------------- atomic files


def write_json(path: Path, obj) -> None:
    atomic_json(path, obj, indent=None, separators=(",", ":"))
    if read_json(path) != obj:
        raise OSError(f"verification failed: {path} does not read back as written")


def read_json(path: Path):
    with open(path) as fh:
        return json.load(fh)


def encode_labels(planes: np.ndarray, visibility: np.ndarray, drivable: np.ndarray | None) -> dict:
    out = {"vehicle": np.packbits(planes.astype(bool), axis=-1), "visibility": visibility.astype(np.uint8)}
    if drivable is not None:
        out["drivable"] = np.packbits(drivable.astype(bool), axis=-1)
    return out


def read_labels(path: Path, grid_shape: tuple[int, int], tasks) -> dict:
    """Decoded labels of one cache file: vehicle [4, X, Y], visibility [X, Y], drivable [X, Y] (uint8)."""
    x, y = grid_shape
    try:
        with np.load(path) as f:
            raw = {k: f[k] for k in f.files}
    except Exception as err:  # zip/CRC/pickle errors all mean the same thing here
        raise ValueError(f"label cache file {path} is unreadable ({type(err).__name__}: {err}); re-run prepare") from err
    wanted = ["vehicle", "visibility"] + (["drivable"] if "drivable" in tasks else [])
    missing = [k for k in wanted if k not in raw]
    if missing:
        raise ValueError(f"label cache file {path} lacks {missing}; re-run prepare")
    out = {"vehicle": np.unpackbits(raw["vehicle"], axis=-1, count=y), "visibility": raw["visibility"]}
    if "drivable" in wanted:
        out["drivable"] = np.unpackbits(raw["drivable"], axis=-1, count=y)
    shapes = {"vehicle": (4, x, y), "visibility": (x, y), "drivable": (x, y)}
    for k, v in out.items():
        if v.shape != shapes[k]:
            raise ValueError(f"label cache file {path}: {k} is {v.shape}, expected {shapes[k]} for this grid")
    return out


def write_labels(path: Path, arrays: dict, grid_shape, tasks) -> None:
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))
    back = read_labels(path, grid_shape, tasks)
    expected = {"vehicle": np.unpackbits(arrays["vehicle"], axis=-1, count=grid_shape[1]), "visibility": arrays["visibility"]}
    if "drivable" in arrays:
        expected["drivable"] = np.unpackbits(arrays["drivable"], axis=-1, count=grid_shape[1])
    if any(not np.array_equal(back[k], v) for k, v in expected.items()):
        path.unlink()
        raise OSError(f"verification failed: {path} does not read back as written")


# ----------------------------------------------------------------------------- prepare


@dataclass
class PrepareReport:
    cache_dir: Path
    samples: int  # keyframes in the index
    computed: int  # label files written this run
    reused: int  # label files kept from an earlier (interrupted) run
    skipped: int  # keyframes without LIDAR_TOP or a camera record
    seconds: float
    label_bytes: int  # total size of the label files


def _calibration_json(cam) -> dict:
    return {"hw": [cam.height, cam.width], "intrinsics": cam.intrinsics.tolist(), "cam_to_ego": cam.cam_to_ego.tolist()}


def _calibration_key(cam) -> str:
    """One entry per distinct calibration: a car keeps its rig for a whole log."""
    return f"{cam.channel}:" + ",".join(f"{v:.9g}" for v in (*cam.intrinsics.ravel(), *cam.cam_to_ego.ravel(), cam.height, cam.width))


def prepare(
    dataroot,
    version: str,
    grid: BevGrid,
    cache_dir=None,
    tasks=("vehicle",),
    include_emergency: bool = True,
    cameras=NUSCENES_CAMERAS,
    box_raster: str = "lss",
    progress: bool = True,
) -> PrepareReport:
    """Compute (or finish computing) the label cache of one nuScenes release; returns a report."""
    start = time.perf_counter()
    grid = BevGrid.from_config(grid)
    cache_dir = Path(cache_dir) if cache_dir else default_cache_dir(dataroot, version, grid, include_emergency, box_raster)
    header = make_header(version, grid, tasks, include_emergency, cameras, box_raster)
    # A resume widens the tasks to what the folder already holds, never narrows them.
    for name in (INDEX, HEADER):
        path = cache_dir / name
        if path.is_file():
            found = read_json(path)
            found = found.get("header", found)
            problems = [p for p in header_mismatch(found, header) if not p.startswith(("tasks", "cameras"))]
            if problems:
                raise CacheMismatch(
                    f"cache {path} was made for other settings: {'; '.join(problems)}; use another data.cache_dir or delete it",
                    widenable=False,
                )
            header["tasks"] = sorted(set(header["tasks"]) | set(found.get("tasks", [])))
            header["cameras"] = [c for c in NUSCENES_CAMERAS if c in set(header["cameras"]) | set(found.get("cameras", []))]
            break

    tables = NuScenesTables(dataroot, version)
    records = list(tables.samples(header["cameras"]))
    skipped = tables.skipped
    if not records:
        raise ValueError(
            f"no keyframe of {tables.tables_dir} has LIDAR_TOP and all of {header['cameras']} "
            f"({skipped} skipped): is sample_data.json complete?"
        )
    # A missing image would only surface mid-training: check them all now (6 stats per keyframe).
    for rec in records:
        for cam in rec.cameras.values():
            if not (tables.dataroot / cam.filename).is_file():
                raise FileNotFoundError(f"camera image of keyframe {rec.token} is missing: {tables.dataroot / cam.filename}")
    # Group by map so each (large) map is decoded once.
    records.sort(key=lambda r: (r.map_filename or "", r.location, r.timestamp))

    (cache_dir / LABELS).mkdir(parents=True, exist_ok=True)
    for stale in (cache_dir / LABELS).glob(".*.tmp-*"):
        stale.unlink()
    if (cache_dir / INDEX).exists():
        (cache_dir / INDEX).unlink()  # the cache is incomplete until the new index lands
    write_json(cache_dir / HEADER, header)

    drivable_source = DrivableSource(tables.dataroot) if "drivable" in header["tasks"] else None
    computed = reused = 0
    entries = []
    drivable_kinds = set()
    calibrations, calibration_ids = [], {}
    for rec in tqdm(records, desc=f"labels {version}", unit="sample", disable=not progress):
        rel = f"{LABELS}/{rec.token}.npz"
        path = cache_dir / rel
        if drivable_source is not None:
            drivable_kinds.add(drivable_source.kind(rec.location))
        if _label_file_ok(path, grid.shape, header["tasks"]):
            reused += 1
        else:
            translation, yaw = label_frame(rec.ego_to_global)
            boxes = box_labels(tables.boxes(rec.token), translation, yaw, include_emergency)
            planes, visibility = vehicle_planes(boxes, grid, box_raster=header["box_raster"])
            drivable = None
            if drivable_source is not None:
                drivable = drivable_source.rasterise(grid, rec.location, rec.map_filename, rec.ego_to_global)
            write_labels(path, encode_labels(planes, visibility, drivable), grid.shape, header["tasks"])
            computed += 1
        cameras = []
        for channel in header["cameras"]:
            cam = rec.cameras[channel]
            key = _calibration_key(cam)
            calibration_ids.setdefault(key, len(calibrations))
            if calibration_ids[key] == len(calibrations):
                calibrations.append(_calibration_json(cam))
            cameras.append([cam.filename, calibration_ids[key]])
        entries.append({"token": rec.token, "scene": rec.scene, "timestamp": rec.timestamp, "label": rel, "cameras": cameras})
    entries.sort(key=lambda e: (e["scene"], e["timestamp"]))
    index = {
        "header": header,
        "drivable_source": sorted(drivable_kinds),
        "skipped": skipped,
        "calibrations": calibrations,
        "samples": entries,
    }
    write_json(cache_dir / INDEX, index)
    size = sum((cache_dir / e["label"]).stat().st_size for e in entries)
    return PrepareReport(cache_dir, len(entries), computed, reused, skipped, time.perf_counter() - start, size)


def _label_file_ok(path: Path, grid_shape, tasks) -> bool:
    if not path.is_file():
        return False
    try:
        read_labels(path, grid_shape, tasks)
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------------- read


def open_index(cache_dir, header: dict) -> dict:
    """The index of a finished cache made for `header`'s settings, or a clear error naming the path."""
    path = Path(cache_dir) / INDEX
    if not path.is_file():
        hint = " (an earlier prepare did not finish)" if (Path(cache_dir) / HEADER).is_file() else ""
        raise FileNotFoundError(
            f"no label cache index at {path}{hint}: run "
            f"python src/prepare.py data=nuscenes data.dataroot=... data.version={header['version']}"
        )
    try:
        index = read_json(path)
    except json.JSONDecodeError as err:
        raise ValueError(f"label cache index {path} is not valid JSON: {err}") from err
    problems = header_mismatch(index.get("header", {}), header)
    if problems:
        widenable = all(p.startswith(("tasks", "cameras")) for p in problems)
        hint = "; run prepare again to add them" if widenable else "; use another data.cache_dir or delete it"
        raise CacheMismatch(f"label cache {path} was made for other settings: {'; '.join(problems)}{hint}", widenable)
    return index
