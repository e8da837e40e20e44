"""The LightningDataModule every dataset plugs into: it only needs `make_dataset(split)`."""

from __future__ import annotations

from collections.abc import Callable

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, RandomSampler

from lara.data.batch import NUSCENES_CAMERAS, check_tasks
from lara.geometry import BevGrid

# The splits each Trainer call reads (keys are lightning's TrainerFn / setup stage values).
STAGE_SPLITS = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",)}
ALL_SPLITS = ("train", "val", "test")
SHUFFLES = ("epoch_seeded", "global_rng")  # data.shuffle


class EpochShuffle(RandomSampler):
    """The training shuffle: epoch e's order depends only on (seed, e), not on torch's global RNG.

    Lightning calls set_epoch(e) before every epoch (as it does for its DistributedSampler). A
    RandomSampler without a generator seeds itself from the global RNG when it is iterated, so the
    order would depend on every earlier draw, and a run continued from a checkpoint (Lightning 2.6
    makes one more train iterator on restore) would see other orders than the uninterrupted run.
    Under DDP Lightning replaces this sampler by its DistributedSampler(seed=the run's seed),
    which also shuffles by (seed, epoch).
    """

    def __init__(self, data_source, seed: int):
        super().__init__(data_source, generator=torch.Generator())
        self.seed = int(seed)
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        # SeedSequence mixes the pair: (seed 1, epoch 0) and (seed 0, epoch 1) get unrelated orders
        self.generator.manual_seed(int(np.random.SeedSequence([self.seed, int(epoch)]).generate_state(1, np.uint64)[0]))


class BevDataModule(L.LightningDataModule):
    """Train / val / test loaders over datasets that follow the batch contract (DESIGN.md).

    Subclasses implement `make_dataset(split)` for split in {"train", "val", "test"} and may
    override `prepare_data()` (runs once, on rank zero: rendering or label caches).
    `shuffle_seed` (the run's seed) fixes the training order of every epoch (EpochShuffle);
    `shuffle="global_rng"` is the plain DataLoader shuffle drawn from torch's global RNG, with which
    the CPU tables in docs/results/ were measured (conventions=v1): it reproduces them, but a run
    continued from a checkpoint then sees other orders than the uninterrupted one.
    """

    def __init__(
        self,
        *,
        grid,
        tasks=("vehicle",),
        image_size=(224, 480),
        cameras=NUSCENES_CAMERAS,
        batch_size: int = 4,
        val_batch_size: int | None = None,
        num_workers: int = 0,
        pin_memory: bool = False,
        total_batch: int | None = None,
        shuffle_seed: int = 0,
        shuffle: str = "epoch_seeded",
    ):
        super().__init__()
        if shuffle not in SHUFFLES:
            raise ValueError(f"data.shuffle={shuffle!r} is unknown; choose one of {list(SHUFFLES)}")
        self.shuffle = shuffle
        self.grid = BevGrid.from_config(grid)
        self.tasks = check_tasks(tasks)
        self.image_size = tuple(int(v) for v in image_size)
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise ValueError(f"data.image_size must be (H, W) with positive sizes, got {image_size}")
        self.cameras = tuple(cameras)
        if not self.cameras:
            raise ValueError("data.cameras is empty: at least one camera is needed")
        if batch_size <= 0:
            raise ValueError(f"data.batch_size must be > 0, got {batch_size}")
        self.batch_size = int(batch_size)
        # Samples an optimizer step averages over; the Trainer reaches it (lara.training.total_batch).
        self.total_batch = None if total_batch is None else int(total_batch)
        self.val_batch_size = int(val_batch_size or batch_size)
        self.num_workers = int(num_workers)
        self.pin_memory = bool(pin_memory)
        self.shuffle_seed = int(shuffle_seed)
        self.datasets: dict[str, Dataset] = {}
        self._wrap: Callable[[Dataset], Dataset] | None = None

    @property
    def num_cameras(self) -> int:
        return len(self.cameras)

    def wrap_datasets(self, wrap: Callable[[Dataset], Dataset]) -> None:
        """Make every split through `wrap` (Dataset -> Dataset): evaluation's rig changes
        (lara.evaluation.rig_changes). Call it before any split is made."""
        if self.datasets:
            raise RuntimeError(f"wrap_datasets() after the splits {sorted(self.datasets)} were made")
        self._wrap = wrap

    def make_dataset(self, split: str) -> Dataset:  # pragma: no cover - abstract
        raise NotImplementedError

    def dataset(self, split: str) -> Dataset:
        if split not in self.datasets:
            ds = self.make_dataset(split)
            self.datasets[split] = ds if self._wrap is None else self._wrap(ds)
        return self.datasets[split]

    def splits_in_use(self) -> tuple[str, ...]:
        """The splits the attached Trainer's running call reads (fit: train + val, test: test);
        all of them without a Trainer. prepare_data() renders only these, so evaluating on a new
        rig does not render a training split it never reads."""
        fn = None if self.trainer is None else self.trainer.state.fn
        return STAGE_SPLITS.get(getattr(fn, "value", fn), ALL_SPLITS)

    def setup(self, stage: str | None = None) -> None:
        for split in STAGE_SPLITS.get(stage, ("train", "val") if stage is None else ()):
            self.dataset(split)

    def _loader(self, split: str, shuffle: bool, batch_size: int) -> DataLoader:
        dataset = self.dataset(split)
        if self.shuffle == "global_rng":
            order = dict(shuffle=shuffle)
        else:
            order = dict(
                sampler=EpochShuffle(dataset, self.shuffle_seed) if shuffle else None,
                # the workers' base seed is drawn from this generator when an iterator is made, not from
                # the global RNG: making a loader's iterator leaves the model's random draws (drop path) alone
                generator=torch.Generator().manual_seed(self.shuffle_seed),
            )
        return DataLoader(
            dataset,
            batch_size=batch_size,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
            drop_last=shuffle,
            **order,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True, self.batch_size)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False, self.val_batch_size)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False, self.val_batch_size)
