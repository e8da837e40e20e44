"""`data=nuscenes`: the nuScenes LightningDataModule (label cache + images)."""

from __future__ import annotations

from pathlib import Path

from lara.data.batch import NUSCENES_CAMERAS
from lara.data.bev import check_box_raster
from lara.data.datamodule import BevDataModule
from lara.data.nuscenes.cache import CacheMismatch, PrepareReport, default_cache_dir, make_header, open_index, prepare
from lara.data.nuscenes.dataset import NuScenesDataset
from lara.data.nuscenes.images import METHODS
from lara.data.nuscenes.schema import check_dataroot
from lara.data.nuscenes.splits import SPLITS, VERSION_SPLITS


class NuScenesDataModule(BevDataModule):
    """Train / val / test over the official scene splits of one nuScenes release.

    `splits` maps "train" / "val" / "test" to an official split name ("train", "val",
    "mini_train", "mini_val") or to a list of scene names; a missing or null entry means the
    release's default (train -> train | mini_train, val -> val | mini_val, test -> same as val).
    `prepare_data()` builds the label cache when it is missing (`auto_prepare`), as
    `python src/prepare.py` does.
    """

    def __init__(
        self,
        *,
        dataroot,
        version: str = "v1.0-trainval",
        cache_dir=None,
        splits=None,
        min_visibility: int = 1,
        box_raster: str = "lss",
        include_emergency: bool = True,
        image_method: str = "cv2_reduced",
        auto_prepare: bool = True,
        grid,
        tasks=("vehicle",),
        image_size=(224, 480),
        cameras=NUSCENES_CAMERAS,
        **loader_kwargs,
    ):
        super().__init__(grid=grid, tasks=tasks, image_size=image_size, cameras=cameras, **loader_kwargs)
        self.box_raster = check_box_raster(box_raster)
        check_dataroot(dataroot, version, tables=False)
        unknown = [c for c in self.cameras if c not in NUSCENES_CAMERAS]
        if unknown:
            raise ValueError(f"data.cameras has unknown channels {unknown}; nuScenes cameras are {list(NUSCENES_CAMERAS)}")
        if not 1 <= int(min_visibility) <= 4:
            raise ValueError(f"data.min_visibility must be a nuScenes visibility token 1..4, got {min_visibility}")
        if image_method not in METHODS:
            raise ValueError(f"data.image_method={image_method!r} is unknown; choose one of {list(METHODS)}")
        self.dataroot = Path(dataroot)
        self.version = version
        self.include_emergency = bool(include_emergency)
        self.cache_dir = Path(cache_dir) if cache_dir else default_cache_dir(dataroot, version, self.grid, include_emergency, self.box_raster)
        self.min_visibility = int(min_visibility)
        self.image_method = image_method
        self.auto_prepare = bool(auto_prepare)
        self.split_scenes = self._resolve_splits(dict(splits or {}))
        self._index = None

    def _resolve_splits(self, splits: dict) -> dict[str, tuple[str, ...]]:
        unknown = sorted(set(splits) - {"train", "val", "test"})
        if unknown:
            raise ValueError(f"data.splits has unknown keys {unknown}; use train, val, test")
        train, val = VERSION_SPLITS[self.version]
        names = {"train": splits.get("train") or train, "val": splits.get("val") or val}
        names["test"] = splits.get("test") or names["val"]
        out = {}
        for key, value in names.items():
            if isinstance(value, str):
                if value not in SPLITS:
                    raise ValueError(f"data.splits.{key}={value!r} is not an official split; known: {sorted(SPLITS)}")
                out[key] = SPLITS[value]
            else:
                out[key] = tuple(value)
        return out

    @property
    def header(self) -> dict:
        return make_header(self.version, self.grid, self.tasks, self.include_emergency, self.cameras, self.box_raster)

    def prepare_data(self) -> None:
        """Build the label cache unless a finished one is there (then only check it matches)."""
        try:
            open_index(self.cache_dir, self.header)
            return
        except FileNotFoundError:
            if not self.auto_prepare:
                raise
        except CacheMismatch as err:
            if not (self.auto_prepare and err.widenable):
                raise
        self.prepare_cache()

    def prepare_cache(self, progress: bool = True) -> PrepareReport:
        """Compute the label cache, or finish an interrupted one (verified label files are kept)."""
        return prepare(
            self.dataroot,
            self.version,
            self.grid,
            cache_dir=self.cache_dir,
            tasks=self.tasks,
            include_emergency=self.include_emergency,
            cameras=self.cameras,
            box_raster=self.box_raster,
            progress=progress,
        )

    def make_dataset(self, split: str) -> NuScenesDataset:
        if self._index is None:
            self._index = open_index(self.cache_dir, self.header)
        scenes = set(self.split_scenes[split])
        records = [r for r in self._index["samples"] if r["scene"] in scenes]
        if not records:
            raise ValueError(
                f"split {split!r} has no keyframes in the label cache {self.cache_dir / 'index.json'} "
                f"({len(self._index['samples'])} keyframes, none in its {len(scenes)} scenes)"
            )
        return NuScenesDataset(
            records,
            calibrations=self._index["calibrations"],
            cached_cameras=self._index["header"]["cameras"],
            dataroot=self.dataroot,
            cache_dir=self.cache_dir,
            grid=self.grid,
            tasks=self.tasks,
            cameras=self.cameras,
            image_size=self.image_size,
            min_visibility=self.min_visibility,
            image_method=self.image_method,
        )
