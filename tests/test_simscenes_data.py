"""SimScenes cache and DataModule: reuse, invalidation, the Hydra config."""

import hydra
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from helpers import CONF
from lara.data.batch import NUSCENES_CAMERAS, check_sample
from lara.data.simscenes import SimScenes, SimScenesDataModule
from lara.geometry import BevGrid

GRID = BevGrid(-25.0, 25.0, -25.0, 25.0, 0.5)


def cached(tmp_path, **kw):
    kw = {"split": "val", "num_samples": 3, "grid": GRID, "cache_dir": tmp_path, "render_processes": 1,
          "progress": False, "tasks": ("vehicle", "drivable"), **kw}
    return SimScenes(**kw)


def test_cache_holds_exactly_the_on_the_fly_samples_and_is_reused(tmp_path):
    ds = cached(tmp_path)
    path = ds.prepare()
    assert path.exists() and path.parent == tmp_path
    fresh = cached(tmp_path, cache_dir=None)
    for i in range(3):
        a, b = ds[i], fresh[i]
        for key in ("images", "intrinsics", "cam_to_ego", "bev", "visibility"):
            assert torch.equal(a[key], b[key]), key
        assert a["token"] == b["token"]
    stamp = path.stat().st_mtime_ns
    again = cached(tmp_path)
    assert again.prepare() == path and path.stat().st_mtime_ns == stamp  # reused, not rendered again
    assert len(list(tmp_path.glob("*.npz"))) == 1


@pytest.mark.parametrize("change", [dict(seed=1), dict(min_visibility=2), dict(image_size=(48, 120)),
                                    dict(num_samples=4), dict(rig="raised"), dict(calibration_jitter=False),
                                    dict(scene={"vehicles": (1, 2)}), dict(tasks=("vehicle",)), dict(split="test"),
                                    dict(box_raster="lss")])
def test_any_setting_that_changes_the_output_changes_the_cache_key(tmp_path, change):
    assert cached(tmp_path, **change).cache_path() != cached(tmp_path).cache_path()


def test_a_cache_whose_arrays_disagree_with_its_record_is_rendered_again(tmp_path, caplog):
    ds = cached(tmp_path)
    path = ds.prepare()
    arrays = dict(np.load(path))
    np.savez(path, **{k: v if k == "meta" else v[:2] for k, v in arrays.items()})
    with caplog.at_level("WARNING"):
        cache = cached(tmp_path).load()
    assert f"SimScenes cache {path} is damaged" in caplog.text and "its record says 3" in caplog.text
    assert len(cache["tokens"]) == 3


def test_datamodule_from_the_hydra_config(tmp_path):
    cfg = OmegaConf.load(CONF / "data" / "simscenes.yaml")
    cfg.grid = OmegaConf.create({"x_min": -25.0, "x_max": 25.0, "y_min": -25.0, "y_max": 25.0, "resolution": 0.5})
    cfg.cache_dir = str(tmp_path)
    cfg.num_train, cfg.num_val, cfg.num_test, cfg.batch_size, cfg.render_processes = 4, 2, 2, 2, 1
    dm = hydra.utils.instantiate(cfg)
    assert isinstance(dm, SimScenesDataModule)
    assert dm.cameras == NUSCENES_CAMERAS and dm.num_cameras == 6 and dm.image_size == (56, 120)
    dm.prepare_data()
    assert len(list(tmp_path.glob("*.npz"))) == 3
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["images"].shape == (2, 6, 3, 56, 120) and batch["bev"].shape == (2, 1, 100, 100)
    check_sample({k: v[0] for k, v in batch.items()}, num_cameras=6, image_hw=(56, 120), grid_shape=(100, 100))


def test_datamodule_with_a_five_camera_rig_and_bad_camera():
    dm = SimScenesDataModule(grid=GRID, rig="five_camera", cache_dir=None, num_train=2, num_val=2, num_test=0)
    assert dm.num_cameras == 5
    dm.setup("fit")
    assert next(iter(dm.val_dataloader()))["images"].shape[1] == 5
    with pytest.raises(ValueError, match="cameras is empty"):
        SimScenesDataModule(grid=GRID, cameras=[])


def test_parallel_rendering_gives_the_same_cache_as_one_process(tmp_path):
    one = cached(tmp_path / "one", num_samples=20).load()
    two = cached(tmp_path / "two", num_samples=20, render_processes=2).load()  # 2 chunks of 16 and 4
    for key in one:
        assert np.array_equal(one[key], two[key]), key


def test_scene_options_from_a_hydra_mapping_change_the_scenes():
    scene = OmegaConf.create({"vehicles": [0, 0], "lightings": [["night", 1.0]], "layouts": ["straight"]})
    dm = SimScenesDataModule(grid=GRID, scene=scene, num_train=2, num_val=0, num_test=0)
    world = dm.dataset("train").world(0)
    assert not any(o.vehicle for o in world.scene.objects)
    assert world.scene.description["lighting"] == "night" and world.scene.description["layout"] == "straight"
