"""SimScenes: the embedded default dataset, procedural 6-camera street scenes with exact labels.

Sample `index` of split `split` is a pure function of (seed, split, index) and of the options:
its random stream is numpy's SeedSequence([seed, split_id, index]), so splits are disjoint by
construction and any worker renders any sample.

Two modes:
- cache_dir=None: every __getitem__ renders its sample (works in DataLoader workers);
- cache_dir=path: the whole split is rendered once (in parallel, with a progress bar) into
  `<cache_dir>/<split>-<key>.npz`, then read into memory. The key hashes every option that
  changes the output plus RENDER_VERSION, so a cache made with other settings is never reused.

A cache file records what it holds (its `meta` entry: CACHE_FORMAT, split, settings key, sample
count) and is checked whenever it is read: a damaged file (truncated, bit-flipped: zip's CRC-32
catches flipped data) is named and rendered again, a file of another split or settings under
this name is refused. Runs that start together on an empty cache render it once: the renderer
holds an flock on `<file>.lock` and the others wait for it, then read its file.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import multiprocessing
import os
import signal
import zipfile
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from lara.data.batch import check_tasks, normalise_image
from lara.data.bev import check_box_raster
from lara.data.simscenes.labels import scene_labels, visibility_tokens
from lara.data.simscenes.layout import SceneOptions, World, generate_world
from lara.data.simscenes.renderer import Rendering, render
from lara.data.simscenes.rig import Jitter, rig_cameras, rig_specs
from lara.geometry import BevGrid, resize_crop_for

# Bump whenever the renderer, the layout generator or the labels change what they produce.
RENDER_VERSION = 2
# Bump whenever the arrays a cache file holds, or its meta record, change.
CACHE_FORMAT = 1
CACHE_ARRAYS = ("images", "intrinsics", "cam_to_ego", "bev", "visibility", "tokens")
SPLITS = {"train": 0, "val": 1, "test": 2}
STRIDE = 8  # the image encoder's output stride: image sizes must be multiples of it
CPU_GRID = BevGrid(-25.0, 25.0, -25.0, 25.0, 0.5)  # conf/grid/cpu.yaml

log = logging.getLogger(__name__)


class CacheMismatchError(ValueError):
    """A readable cache file that holds another split, other settings or another sample count."""


class DamagedCacheError(ValueError):
    """A cache file that cannot be read whole, or whose arrays disagree with its meta record."""


class SimScenes(Dataset):
    """Procedural street scenes in the batch contract of DESIGN.md.

    Args:
        split: "train", "val" or "test".
        num_samples: samples in the split (>= 0).
        seed: dataset seed; with split and index it fixes every sample.
        image_size: (H, W), multiples of 8, as a nuScenes 1600 x 900 image resized to width W
            and cropped from the top to height H.
        grid: BevGrid or mapping (x_min, x_max, y_min, y_max, resolution); default the CPU grid.
        tasks: label channels of `bev`, in order, from ("vehicle", "drivable").
        rig: "nuscenes", "five_camera", "raised" or "shifted" (see rig.py).
        cameras: optional subset of the rig's cameras (names, in the order wanted).
        min_visibility: vehicles with a lower nuScenes token (1..4) are left out of `bev`
            (the visibility map keeps them).
        box_raster: "centre" or "lss", the rule drawing vehicle boxes (lara.data.bev).
        calibration_jitter: per-sample calibration noise, std `jitter_rotation_deg` on yaw, pitch
            and roll and `jitter_translation_cm` on the translation.
        scene: SceneOptions or mapping of its fields (densities, layouts, ranges, lightings).
        cache_dir: None (render on the fly) or a folder for the rendered split.
        render_processes: processes for rendering the cache (default: all cores).
        progress: show a progress bar while rendering the cache.
    """

    def __init__(
        self,
        split: str = "train",
        num_samples: int = 1000,
        seed: int = 0,
        image_size=(56, 120),
        grid=None,
        tasks=("vehicle",),
        rig: str = "nuscenes",
        cameras=None,
        min_visibility: int = 1,
        box_raster: str = "centre",
        calibration_jitter: bool = True,
        jitter_rotation_deg: float = 0.5,
        jitter_translation_cm: float = 2.0,
        scene=None,
        cache_dir=None,
        render_processes: int | None = None,
        progress: bool = True,
    ):
        if split not in SPLITS:
            raise ValueError(f"split must be one of {list(SPLITS)}, got {split!r}")
        if isinstance(num_samples, bool) or int(num_samples) != num_samples or num_samples < 0:
            raise ValueError(f"num_samples must be an integer >= 0, got {num_samples!r}")
        self.split, self.num_samples, self.seed = split, int(num_samples), int(seed)
        self.image_size = tuple(int(v) for v in image_size)
        if len(self.image_size) != 2 or min(self.image_size) <= 0 or any(v % STRIDE for v in self.image_size):
            raise ValueError(
                f"image_size must be (H, W) with positive multiples of the encoder stride {STRIDE}, "
                f"got {tuple(image_size)}")
        resize_crop_for((900, 1600), self.image_size)  # raises when H is too tall for W
        self.grid = CPU_GRID if grid is None else BevGrid.from_config(grid)
        self.tasks = check_tasks(tasks)
        self.rig = rig
        self.specs = rig_specs(rig, cameras)
        self.cameras = tuple(s.name for s in self.specs)
        if not 1 <= int(min_visibility) <= 4:
            raise ValueError(f"min_visibility must be a nuScenes token in 1..4, got {min_visibility}")
        self.min_visibility = int(min_visibility)
        self.box_raster = check_box_raster(box_raster)
        if jitter_rotation_deg < 0 or jitter_translation_cm < 0:
            raise ValueError(f"calibration jitter must be >= 0, got {jitter_rotation_deg} deg, {jitter_translation_cm} cm")
        self.jitter = Jitter(float(jitter_rotation_deg), float(jitter_translation_cm)) if calibration_jitter else None
        self.scene_options = SceneOptions.from_mapping(scene)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.render_processes = render_processes
        self.progress = progress
        self._cache: dict | None = None

    # ------------------------------------------------------------------ identity

    def settings(self) -> dict:
        """Every option that changes what the split contains (the cache key hashes this)."""
        return {
            "render_version": RENDER_VERSION,
            "split": self.split,
            "num_samples": self.num_samples,
            "seed": self.seed,
            "image_size": list(self.image_size),
            "grid": asdict(self.grid),
            "tasks": list(self.tasks),
            "rig": self.rig,
            "cameras": list(self.cameras),
            "min_visibility": self.min_visibility,
            "box_raster": self.box_raster,
            "jitter": None if self.jitter is None else asdict(self.jitter),
            "scene": self.scene_options.as_dict(),
        }

    def cache_key(self) -> str:
        blob = json.dumps(self.settings(), sort_keys=True, default=list)
        return hashlib.sha256(blob.encode()).hexdigest()[:20]

    def cache_path(self) -> Path | None:
        return None if self.cache_dir is None else self.cache_dir / f"{self.split}-{self.cache_key()}.npz"

    def token(self, index: int) -> str:
        return f"simscenes-{self.split}-s{self.seed}-{index:06d}"

    def __len__(self) -> int:
        return self.num_samples

    # ------------------------------------------------------------------ rendering

    def rng(self, index: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.seed, SPLITS[self.split], int(index)]))

    def world(self, index: int, rng: np.random.Generator | None = None) -> World:
        return generate_world(self.rng(index) if rng is None else rng, self.scene_options)

    def render_world(self, world_scene, rng: np.random.Generator | None,
                     depth: bool = False) -> tuple[np.ndarray, np.ndarray, Rendering]:
        """Calibrate the rig for this sample (jitter) and render a scene (ego frame)."""
        intrinsics, cam_to_ego = rig_cameras(self.specs, self.image_size, rng, self.jitter if rng is not None else None)
        return intrinsics, cam_to_ego, render(world_scene, intrinsics, cam_to_ego, self.image_size, rng, depth=depth)

    def render_details(self, index: int, depth: bool = False) -> dict:
        """Everything about one sample, numpy: scene, rendering (with id buffers), labels."""
        if not 0 <= index < self.num_samples:
            raise IndexError(f"index {index} out of range for {self.split} split of {self.num_samples}")
        rng = self.rng(index)
        world = self.world(index, rng)
        return self.render_scene(world.scene, rng, self.token(index), depth=depth)

    def render_scene(self, scene, rng: np.random.Generator | None = None, token: str = "scene",
                     depth: bool = False) -> dict:
        """Render and label any scene (ego frame), e.g. a hand-made one, with this dataset's rig.

        rng=None: nominal calibration (no jitter) and noise-free images.
        """
        intrinsics, cam_to_ego, rendering = self.render_world(scene, rng, depth)
        tokens = visibility_tokens(rendering)
        vehicle, drivable, visibility = scene_labels(scene, tokens, self.grid, self.min_visibility, self.box_raster)
        return {
            "scene": scene,
            "rendering": rendering,
            "object_tokens": tokens,
            "images": rendering.images,
            "intrinsics": intrinsics.astype(np.float32),
            "cam_to_ego": cam_to_ego.astype(np.float32),
            "vehicle": vehicle,
            "drivable": drivable,
            "visibility": visibility,
            "token": token,
        }

    def _bev(self, vehicle: np.ndarray, drivable: np.ndarray) -> np.ndarray:
        channels = {"vehicle": vehicle, "drivable": drivable}
        return np.stack([channels[t] for t in self.tasks])

    def __getitem__(self, index: int) -> dict:
        if not -self.num_samples <= index < self.num_samples:
            raise IndexError(f"index {index} out of range for {self.split} split of {self.num_samples}")
        index = index % self.num_samples
        if self.cache_dir is not None:
            cache = self.load()
            images = cache["images"][index]
            bev = np.unpackbits(cache["bev"][index], axis=-1, count=self.grid.shape[1])
            intrinsics, cam_to_ego = cache["intrinsics"][index], cache["cam_to_ego"][index]
            visibility, token = cache["visibility"][index], str(cache["tokens"][index])
        else:
            d = self.render_details(index)
            images, intrinsics, cam_to_ego = d["images"], d["intrinsics"], d["cam_to_ego"]
            bev, visibility, token = self._bev(d["vehicle"], d["drivable"]), d["visibility"], d["token"]
        return self.to_sample(images, intrinsics, cam_to_ego, bev, visibility, token)

    @staticmethod
    def to_sample(images, intrinsics, cam_to_ego, bev, visibility, token) -> dict:
        """numpy arrays -> the batch contract dict (torch tensors)."""
        return {
            "images": torch.from_numpy(np.stack([normalise_image(im) for im in images])),
            "intrinsics": torch.from_numpy(np.asarray(intrinsics, dtype=np.float32)),
            "cam_to_ego": torch.from_numpy(np.asarray(cam_to_ego, dtype=np.float32)),
            "bev": torch.from_numpy(bev.astype(np.float32)),
            "visibility": torch.from_numpy(np.ascontiguousarray(visibility, dtype=np.uint8)),
            "token": token,
        }

    # ------------------------------------------------------------------ cache

    def render_arrays(self, indices) -> dict:
        """Compact arrays of some samples (what the cache stores)."""
        out = {"images": [], "intrinsics": [], "cam_to_ego": [], "bev": [], "visibility": [], "tokens": []}
        for i in indices:
            d = self.render_details(int(i))
            out["images"].append(d["images"])
            out["intrinsics"].append(d["intrinsics"])
            out["cam_to_ego"].append(d["cam_to_ego"])
            out["bev"].append(np.packbits(self._bev(d["vehicle"], d["drivable"]).astype(bool), axis=-1))
            out["visibility"].append(d["visibility"])
            out["tokens"].append(d["token"])
        return {k: np.stack(v) if k != "tokens" else np.asarray(v) for k, v in out.items()}

    def meta(self) -> dict:
        """What a cache file of this split records about itself (checked when it is read)."""
        return {"format": CACHE_FORMAT, "split": self.split, "settings_key": self.cache_key(),
                "count": self.num_samples}

    def prepare(self) -> Path:
        """Render the split into the cache unless a valid file with these exact settings exists."""
        self.load()
        return self.cache_path()

    def load(self) -> dict:
        """The cached split in memory: read and checked, rendered first when missing or damaged."""
        if self._cache is None:
            path = self.cache_path()
            if path is None:
                raise ValueError("prepare() / load() need a cache_dir")
            # Files appear by an atomic rename, so reading without the lock sees a whole file or none.
            cache = self._read_checked(path, warn=True)
            if cache is None:
                path.parent.mkdir(parents=True, exist_ok=True)
                with _file_lock(path.with_name(path.name + ".lock")):
                    cache = self._read_checked(path, warn=False)  # another run may have rendered it meanwhile
                    if cache is None:
                        self._render_into(path)
                        cache = self._read_checked(path, warn=False)
                if cache is None:
                    raise DamagedCacheError(f"SimScenes cache {path} was just rendered but cannot be read back")
            self._cache = cache
        return self._cache

    def _read_checked(self, path: Path, warn: bool) -> dict | None:
        """The arrays of a valid cache file; None when it is missing or damaged (to be rendered again).

        Raises CacheMismatchError for a readable file of another split, settings or count: it was
        copied or renamed, and rendering over it would hide that.
        """
        if not path.exists():
            return None
        try:
            cache = _read_cache_file(path)
            if "meta" not in cache:
                raise DamagedCacheError(f"no record of what it holds (written before cache format {CACHE_FORMAT})")
            meta = json.loads(str(cache.pop("meta")))
            if meta.get("format") != CACHE_FORMAT:
                raise DamagedCacheError(f"cache format {meta.get('format')}, this code reads format {CACHE_FORMAT}")
            lengths = {k: len(cache[k]) for k in CACHE_ARRAYS}
            if set(lengths.values()) != {meta["count"]}:
                raise DamagedCacheError(f"its arrays hold {lengths} samples, its record says {meta['count']}")
        except (DamagedCacheError, zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as err:
            if warn:
                log.warning("SimScenes cache %s is damaged or unreadable (%s: %s): rendering it again",
                            path, type(err).__name__, err)
            return None
        want = self.meta()
        if {k: meta.get(k) for k in want} != want:
            raise CacheMismatchError(
                f"SimScenes cache {path} holds split {meta['split']!r} with settings {meta['settings_key']} "
                f"({meta['count']} samples), but this run needs split {want['split']!r} with settings "
                f"{want['settings_key']} ({want['count']} samples): the file was copied or renamed. Delete it "
                "(it is rendered again) or give it back its own name, "
                f"{meta['split']}-{meta['settings_key']}.npz")
        return cache

    def _render_into(self, path: Path) -> None:
        """Render the split and write it to `path` atomically (a damaged file there is replaced only now)."""
        log.info("SimScenes %s: rendering %d samples into %s", self.split, self.num_samples, path)
        processes = self.render_processes or os.cpu_count() or 1
        chunks = [range(i, min(i + 16, self.num_samples)) for i in range(0, self.num_samples, 16)]
        from tqdm.auto import tqdm

        bar = tqdm(total=self.num_samples, desc=f"SimScenes {self.split}: rendering cache", disable=not self.progress)
        parts = []
        if processes <= 1 or len(chunks) <= 1:
            for chunk in chunks:
                parts.append(self.render_arrays(chunk))
                bar.update(len(chunk))
        else:
            # fork where available: workers start at once and nothing re-runs the caller's
            # `__main__` (spawn would, in an unguarded script). They only use numpy and OpenCV.
            # OpenCV's thread pool does not survive a fork (cv2.setNumThreads in a forked child
            # deadlocks): the children inherit a single-threaded OpenCV instead.
            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
            cv_threads = cv2.getNumThreads()
            cv2.setNumThreads(1)
            try:
                with render_pool(ctx, min(processes, len(chunks)), self._worker_state()) as pool:
                    for arrays in pool.imap(_render_chunk, [(c.start, c.stop) for c in chunks]):
                        parts.append(arrays)
                        bar.update(len(arrays["tokens"]))
                    pool.close()  # every worker ends on its sentinel; the exit's terminate() finds none left
                    pool.join()
            finally:
                cv2.setNumThreads(cv_threads)
        bar.close()
        arrays = _concat(parts, self)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
        np.savez(tmp, meta=np.array(json.dumps(self.meta())), **arrays)
        os.replace(tmp, path)  # atomic: a half-written cache is never picked up
        path.with_suffix(".json").write_text(json.dumps(self.settings(), indent=1, default=list))

    def _worker_state(self) -> dict:
        state = dict(self.__dict__)
        state["_cache"] = None
        return state


def _read_cache_file(path: Path) -> dict:
    """Every array of a cache file, read whole (so zip checks each one's CRC-32)."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


@contextmanager
def _file_lock(path: Path):
    """An exclusive flock on `path`, waited for. The kernel drops it when its process dies, so a
    killed render never leaves a stale lock; the lock file itself stays (deleting it would race)."""
    with open(path, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("waiting for %s: another process is rendering this SimScenes split", path)
            fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _concat(parts: list, ds: SimScenes) -> dict:
    if not parts:
        c, (h, w), (x, y) = len(ds.cameras), ds.image_size, ds.grid.shape
        return {"images": np.zeros((0, c, h, w, 3), np.uint8), "intrinsics": np.zeros((0, c, 3, 3), np.float32),
                "cam_to_ego": np.zeros((0, c, 4, 4), np.float32),
                "bev": np.zeros((0, len(ds.tasks), x, (y + 7) // 8), np.uint8),
                "visibility": np.zeros((0, x, y), np.uint8), "tokens": np.zeros(0, dtype="<U1")}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


_WORKER: SimScenes | None = None


def render_pool(ctx, processes: int, state: dict):
    """The worker processes of a cache render (a multiprocessing Pool of `ctx`), each holding `state`."""
    return ctx.Pool(processes, initializer=_worker_init, initargs=(state,))


def _worker_init(state: dict) -> None:
    # A forked worker inherits its parent's signal handlers, and a trainer catches SIGTERM (Lightning's
    # signal connector is installed before prepare_data renders): with the handler, a worker ignores the
    # SIGTERM of Pool.terminate() and the pool's exit waits for it forever (seen in a 2-process sweep).
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    global _WORKER
    _WORKER = SimScenes.__new__(SimScenes)
    _WORKER.__dict__.update(state)


def _render_chunk(bounds) -> dict:
    return _WORKER.render_arrays(range(*bounds))
