"""The LightningDataModule of SimScenes (`data=simscenes`, conf/data/simscenes.yaml)."""

from __future__ import annotations

from lara.data.datamodule import BevDataModule
from lara.data.simscenes.dataset import SimScenes
from lara.data.simscenes.rig import rig_specs


class SimScenesDataModule(BevDataModule):
    """Train / val / test SimScenes splits of fixed sizes.

    With a `cache_dir`, `prepare_data()` renders the splits the Trainer call reads, once (in
    parallel, progress bar), and `setup()` reads them into memory; later epochs and runs reuse the
    cache. Without one, samples are rendered on the fly in the DataLoader workers.
    `cameras=None` takes every camera of the rig (nuScenes order for the default rig).
    """

    def __init__(
        self,
        *,
        grid,
        tasks=("vehicle",),
        image_size=(56, 120),
        cameras=None,
        rig: str = "nuscenes",
        num_train: int = 2000,
        num_val: int = 200,
        num_test: int = 200,
        seed: int = 0,
        batch_size: int = 4,
        val_batch_size: int | None = None,
        num_workers: int = 0,
        pin_memory: bool = False,
        total_batch: int | None = None,
        shuffle_seed: int = 0,
        shuffle: str = "epoch_seeded",
        cache_dir=None,
        render_processes: int | None = None,
        min_visibility: int = 1,
        box_raster: str = "centre",
        calibration_jitter: bool = True,
        jitter_rotation_deg: float = 0.5,
        jitter_translation_cm: float = 2.0,
        scene=None,
    ):
        names = tuple(s.name for s in rig_specs(rig, None if cameras is None else list(cameras)))
        super().__init__(grid=grid, tasks=tasks, image_size=image_size, cameras=names, batch_size=batch_size,
                         val_batch_size=val_batch_size, num_workers=num_workers, pin_memory=pin_memory,
                         total_batch=total_batch, shuffle_seed=shuffle_seed, shuffle=shuffle)
        self.sizes = {"train": num_train, "val": num_val, "test": num_test}
        self.options = dict(
            seed=seed, image_size=self.image_size, grid=self.grid, tasks=self.tasks, rig=rig, cameras=names,
            min_visibility=min_visibility, box_raster=box_raster, calibration_jitter=calibration_jitter,
            jitter_rotation_deg=jitter_rotation_deg, jitter_translation_cm=jitter_translation_cm,
            scene=None if scene is None else dict(scene), cache_dir=cache_dir, render_processes=render_processes,
        )
        for split in self.sizes:  # fail at construction, not after the first epoch
            self._make(split, 0)
        self._prepared: dict[str, SimScenes] = {}  # split -> dataset prepare_data() has read

    def _make(self, split: str, num_samples: int | None = None) -> SimScenes:
        n = self.sizes[split] if num_samples is None else num_samples
        return SimScenes(split=split, num_samples=n, **self.options)

    def prepare_data(self) -> None:
        if self.options["cache_dir"] is None:
            return
        for split in self.splits_in_use():
            if self.sizes[split] > 0 and split not in self.datasets:
                # prepare() reads and checks the whole file: make_dataset() reuses what it read.
                self._prepared[split] = self._make(split)
                self._prepared[split].prepare()

    def make_dataset(self, split: str) -> SimScenes:
        ds = self._prepared.pop(split) if split in self._prepared else self._make(split)
        if ds.cache_dir is not None and len(ds):
            ds.load()  # in the main process, before DataLoader workers fork
        return ds
