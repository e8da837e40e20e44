"""`data=nuscenes` through the training entry point, and the nuScenes experiment configs."""

from __future__ import annotations

import json

import pytest
from hydra.utils import instantiate

from helpers import compose, make_dataroot, train_one_step


@pytest.mark.slow  # subprocess CLI run
@pytest.mark.parametrize("grid", ["setting1"])  # setting2: tests/test_nuscenes_export.py trains on it
def test_one_lara_training_step_runs_through_data_nuscenes_on_the_real_fixture(grid, tmp_path):
    root = make_dataroot(tmp_path / "nuscenes")
    args = [
        "experiment=nuscenes_mini_smoke", f"grid={grid}",
        f"data.dataroot={root}", "data.splits.val=[scene-0061]",  # the fixture's only complete keyframe
        "data.batch_size=1", "trainer.fast_dev_run=1", "run_test=false",
    ]
    train_one_step(args, tmp_path)
    # The cache was built on the way (auto_prepare), for this grid.
    (index,) = list(root.glob("lara_cache/v1.0-mini/*/index.json"))
    header = json.loads(index.read_text())["header"]
    assert (header["version"], header["grid"]["resolution"]) == ("v1.0-mini", 0.25 if grid == "setting1" else 0.5)


@pytest.mark.parametrize(
    "experiment, grid_shape, min_visibility, tasks",
    [
        ("paper_setting2_vis0", (200, 200), 1, ("vehicle",)),
        ("paper_setting1_vis40", (400, 200), 2, ("vehicle",)),
        ("paper_setting2_vis40", (200, 200), 2, ("vehicle",)),
        ("nuscenes_drivable", (200, 200), 1, ("drivable",)),
        ("nuscenes_mini_smoke", (200, 200), 1, ("vehicle",)),
    ],
)
def test_nuscenes_experiments_build_their_datamodule(experiment, grid_shape, min_visibility, tasks, tmp_path):
    root = make_dataroot(tmp_path / "nuscenes")
    (root / "v1.0-trainval").symlink_to(root / "v1.0-mini")  # only the folder must exist to build
    cfg = compose([f"experiment={experiment}", f"data.dataroot={root}"])
    dm = instantiate(cfg.data, _convert_="all")
    assert (dm.grid.shape, dm.min_visibility, dm.tasks) == (grid_shape, min_visibility, tasks)
    assert dm.image_size == ((112, 240) if experiment == "nuscenes_mini_smoke" else (224, 480))
    assert dm.version == ("v1.0-mini" if experiment == "nuscenes_mini_smoke" else "v1.0-trainval")
    assert len(dm.split_scenes["train"]) == (8 if experiment == "nuscenes_mini_smoke" else 700)
