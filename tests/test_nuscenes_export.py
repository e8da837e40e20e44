"""nuScenes pipeline on a SimScenes export: prepare + load gives back SimScenes' own exact labels.

The expected labels are computed by SimScenes from its world in the ego frame (lara.data.simscenes
.labels.scene_labels), not from the exported tables: the export's global placement, quaternions,
(w, l, h) sizes and yaw-only label frame all have to be undone correctly by the nuScenes reader.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import train_one_step
from lara.data.batch import check_sample
from lara.data.nuscenes import NuScenesDataModule
from lara.data.simscenes.export import ExportedScene, main as export_main, token
from lara.data.simscenes.labels import scene_labels
from lara.data.simscenes.layout import SceneOptions
from lara.geometry import BevGrid

SCENES, SAMPLES, HW, SEED, STEP = 2, 3, (180, 320), 0, 5.0
GRIDS = {"setting1": BevGrid(-50.0, 50.0, -25.0, 25.0, 0.25), "setting2": BevGrid(-50.0, 50.0, -50.0, 50.0, 0.5)}


@pytest.fixture(scope="module")
def export_root(tmp_path_factory):
    out = tmp_path_factory.mktemp("simscenes_export")
    export_main([str(out), "--scenes", str(SCENES), "--samples-per-scene", str(SAMPLES),
                 "--image-size", *map(str, HW), "--seed", str(SEED), "--step", str(STEP)])
    return out


@pytest.fixture(scope="module", params=sorted(GRIDS))
def prepared(request, export_root):
    grid = GRIDS[request.param]
    dm = NuScenesDataModule(dataroot=export_root, version="v1.0-mini", grid=grid, tasks=["vehicle", "drivable"],
                            image_size=(112, 240), batch_size=1)
    report = dm.prepare_cache(progress=False)
    return dm, report, grid


def simscenes_truth(root, grid: BevGrid, min_visibility: int) -> dict:
    """token -> (vehicle, drivable, visibility) computed by SimScenes in the ego frame."""
    anns = json.loads((root / "v1.0-mini" / "sample_annotation.json").read_text())
    vis = {(a["sample_token"], a["instance_token"]): int(a["visibility_token"]) for a in anns}
    truth = {}
    for si in range(SCENES):
        sc = ExportedScene(SEED, si, SAMPLES, STEP, HW, "nuscenes", SceneOptions())
        for k in range(SAMPLES):
            sample = token("sample", SEED, si, k)
            x, y, yaw = sc.world.ego_pose(sc.steps[k])
            scene = sc.world.scene.transformed(x, y, yaw)
            tokens = np.array([vis.get((sample, token("instance", SEED, si, j)), 1) for j in range(len(scene.objects))])
            # data=nuscenes draws boxes with the official rule by default (data.box_raster=lss)
            truth[sample] = scene_labels(scene, tokens, grid, min_visibility, box_raster="lss"), scene
    return truth


def loaded(dm, split_names=("train", "val")):
    out = {}
    for split in split_names:
        ds = dm.dataset(split)
        for i in range(len(ds)):
            s = ds[i]
            out[s["token"]] = s
    return out


def test_prepare_keeps_every_exported_keyframe(prepared):
    dm, report, _ = prepared
    assert (report.samples, report.skipped) == (SCENES * SAMPLES, 0)
    # mini_train holds scene-0061, mini_val scene-0103 (the export names its scenes after v1.0-mini).
    assert (len(dm.dataset("train")), len(dm.dataset("val"))) == (SAMPLES, SAMPLES)


def test_vehicle_footprints_land_in_the_cells_simscenes_draws(prepared, export_root):
    dm, _, grid = prepared
    truth = simscenes_truth(export_root, grid, min_visibility=1)
    for tok, sample in loaded(dm).items():
        check_sample(sample, num_cameras=6, image_hw=(112, 240), grid_shape=grid.shape, num_tasks=2)
        (vehicle, _, visibility), scene = truth[tok]
        assert vehicle.sum() > 0
        np.testing.assert_array_equal(sample["bev"][0].numpy(), vehicle)
        np.testing.assert_array_equal(sample["visibility"].numpy(), visibility)
        # Orientation: a vehicle ahead of the ego (x > 5 m) is drawn in rows past the middle.
        ahead = [o for o in scene.objects if o.vehicle and o.center[0] > 5 and abs(o.center[1]) < grid.y_max - 3]
        for obj in ahead[:3]:
            i, j = np.round(grid.metres_to_index(np.asarray(obj.center[:2]))).astype(int)
            if 0 <= i < grid.shape[0]:
                assert i > grid.shape[0] // 2 and sample["visibility"][i, j] != 255


def test_vis40_drops_exactly_the_token_1_boxes(prepared, export_root):
    dm, _, grid = prepared
    vis40 = NuScenesDataModule(dataroot=export_root, version="v1.0-mini", grid=grid, tasks=["vehicle"],
                               image_size=(112, 240), min_visibility=2, batch_size=1)
    truth = simscenes_truth(export_root, grid, min_visibility=2)
    dropped = 0
    everything = loaded(dm)
    for tok, sample in loaded(vis40).items():
        (vehicle, _, _), _ = truth[tok]
        np.testing.assert_array_equal(sample["bev"][0].numpy(), vehicle)
        dropped += int(everything[tok]["bev"][0].sum() - sample["bev"][0].sum())
    assert dropped > 0, "the export should hold some token-1 vehicles for this test to mean something"


def test_drivable_area_matches_simscenes_up_to_the_map_pixels(prepared, export_root):
    dm, _, grid = prepared
    truth = simscenes_truth(export_root, grid, min_visibility=1)
    for tok, sample in loaded(dm).items():
        (_, drivable, _), _ = truth[tok]
        got = sample["bev"][1].numpy().astype(bool)
        want = drivable.astype(bool)
        # The export stores the road as a 10 px/m mask: only cells whose centre lies within a map
        # pixel of an edge may differ.
        iou = (got & want).sum() / (got | want).sum()
        assert iou > 0.98, (tok, iou)
        assert (got != want).sum() <= 0.02 * want.sum()


@pytest.mark.slow  # subprocess CLI run
def test_one_lara_training_step_runs_through_data_nuscenes_on_the_export(export_root, tmp_path):
    args = ["experiment=nuscenes_mini_smoke", f"data.dataroot={export_root}", f"data.cache_dir={tmp_path / 'cache'}",
            "trainer.fast_dev_run=1", "run_test=false"]
    train_one_step(args, tmp_path)


def test_an_interrupted_prepare_resumes_keeping_what_it_wrote(export_root, tmp_path, monkeypatch):
    from lara.data.nuscenes import cache as cache_module

    grid = GRIDS["setting2"]
    real_write, calls = cache_module.write_labels, []

    def interrupted_after_two(*args, **kw):
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C during the third label file
        calls.append(args[0])
        real_write(*args, **kw)

    monkeypatch.setattr(cache_module, "write_labels", interrupted_after_two)
    with pytest.raises(KeyboardInterrupt):
        cache_module.prepare(export_root, "v1.0-mini", grid, cache_dir=tmp_path / "c", progress=False)
    monkeypatch.undo()
    assert not (tmp_path / "c" / "index.json").exists()
    assert sorted((tmp_path / "c" / "labels").iterdir()) == sorted(calls)
    report = cache_module.prepare(export_root, "v1.0-mini", grid, cache_dir=tmp_path / "c", progress=False)
    assert (report.reused, report.computed, report.samples) == (2, SCENES * SAMPLES - 2, SCENES * SAMPLES)
