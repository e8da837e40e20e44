"""nuScenes: a small JSON-schema reader, labels, the label cache, the dataset and `data=nuscenes`.

Training imports only the cache reader, the image path and the dataset; the tables are read by
`prepare` (python src/prepare.py) alone.
"""

from lara.data.nuscenes.cache import PrepareReport, open_index, prepare
from lara.data.nuscenes.datamodule import NuScenesDataModule
from lara.data.nuscenes.dataset import NuScenesDataset
from lara.data.nuscenes.splits import SPLITS, VERSION_SPLITS, split_scenes

__all__ = [
    "NuScenesDataModule",
    "NuScenesDataset",
    "PrepareReport",
    "SPLITS",
    "VERSION_SPLITS",
    "open_index",
    "prepare",
    "split_scenes",
]
