"""SimScenes: determinism, splits, labels against geometry, renderer against the contract."""

import math

import numpy as np
import pytest
import torch

from lara.data.batch import NUSCENES_CAMERAS, check_sample
from lara.data.bev import NO_VEHICLE
from lara.data.simscenes import SimScenes
from lara.data.simscenes.scene import Scene, SceneObject
from lara.geometry import BevGrid, project_points

GRID = BevGrid(-25.0, 25.0, -25.0, 25.0, 0.5)


def make(split="train", n=4, **kw):
    kw.setdefault("grid", GRID)
    return SimScenes(split=split, num_samples=n, seed=0, **kw)


def one_object_scene(*objects) -> Scene:
    return Scene(objects=list(objects))


def test_sample_follows_the_batch_contract():
    ds = make(tasks=("vehicle", "drivable"))
    sample = ds[0]
    check_sample(sample, num_cameras=6, image_hw=(56, 120), grid_shape=(100, 100), num_tasks=2)
    assert ds.cameras == NUSCENES_CAMERAS
    assert set(torch.unique(sample["bev"]).tolist()) <= {0.0, 1.0}
    assert sample["bev"][1].sum() > 0, "the ego stands on a road: some cells are drivable"
    tokens = set(torch.unique(sample["visibility"]).tolist())
    assert tokens <= {1, 2, 3, 4, NO_VEHICLE}


def test_same_seed_split_index_gives_the_same_sample_and_indices_differ():
    a, b = make()[1], make()[1]
    for key in ("images", "intrinsics", "cam_to_ego", "bev", "visibility"):
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["images"], make()[2]["images"])


def test_splits_are_disjoint():
    worlds = {split: [make(split).world(i) for i in range(4)] for split in ("train", "val", "test")}
    tokens = {split: {make(split).token(i) for i in range(4)} for split in worlds}
    assert not (tokens["train"] & tokens["val"] or tokens["train"] & tokens["test"] or tokens["val"] & tokens["test"])
    # The same index in two splits is a different world (different objects).
    for i in range(4):
        centres = [tuple(o.center for o in worlds[s][i].scene.objects) for s in worlds]
        assert len(set(centres)) == 3


def test_a_box_of_known_pose_covers_the_expected_cells():
    ds = make(tasks=("vehicle", "drivable"))
    # A 4 m x 2 m car centred at (10, 5): x in [8, 12] -> i 66..73, y in [4, 6] -> j 58..61.
    car = SceneObject("car", (10.0, 5.0), 0.0, (4.0, 2.0, 1.6))
    d = ds.render_scene(one_object_scene(car))
    cells = np.argwhere(d["vehicle"])
    assert len(cells) == 32
    assert (cells.min(0).tolist(), cells.max(0).tolist()) == ([66, 58], [73, 61])
    # Turned by 90 degrees it spans 4 cells along x and 8 along y.
    d = ds.render_scene(one_object_scene(SceneObject("car", (10.0, 5.0), math.pi / 2, (4.0, 2.0, 1.6))))
    cells = np.argwhere(d["vehicle"])
    assert (cells.min(0).tolist(), cells.max(0).tolist()) == ([68, 56], [71, 63])
    # The visibility map carries the car's token on the same cells, background elsewhere.
    assert set(np.unique(d["visibility"][d["vehicle"] == 1])) == {4}
    assert (d["visibility"][d["vehicle"] == 0] == NO_VEHICLE).all()
    assert d["drivable"].sum() == 0  # no road in this scene


def test_a_vehicle_hidden_behind_a_wall_gets_token_1_and_in_the_open_token_4():
    ds = make(min_visibility=2)
    car = SceneObject("car", (18.0, 0.0), 0.0, (4.5, 1.9, 1.6))
    wall = SceneObject("building", (9.0, 0.0), 0.0, (1.0, 30.0, 6.0))
    hidden = ds.render_scene(one_object_scene(car, wall))
    assert hidden["object_tokens"][0] == 1
    assert hidden["rendering"].visible_pixels[0] == 0 and hidden["rendering"].unoccluded_pixels[0] > 0
    # min_visibility=2 drops it from the target, the visibility map keeps it as token 1.
    assert hidden["vehicle"].sum() == 0
    assert (hidden["visibility"] == 1).sum() == 9 * 4  # 4.5 x 1.9 m -> 9 x 4 cell centres
    seen = ds.render_scene(one_object_scene(car))
    assert seen["object_tokens"][0] == 4 and seen["vehicle"].sum() == 36


def test_an_object_behind_a_camera_is_never_drawn_in_it():
    ds = make()
    behind = SceneObject("bus", (-12.0, 0.0), 0.0, (11.0, 2.9, 3.4))
    d = ds.render_scene(one_object_scene(behind))
    ids = d["rendering"].ids
    front = ds.cameras.index("CAM_FRONT")
    assert (ids[front] == 1).sum() == 0
    assert (ids[ds.cameras.index("CAM_BACK")] == 1).sum() > 100
    # Random scenes: an object whose every corner is behind a camera has no pixel in it.
    for index in range(3):
        d = ds.render_details(index)
        for c in range(len(ds.cameras)):
            for k, obj in enumerate(d["scene"].objects):
                corners = np.concatenate([np.c_[obj.footprint(), np.full(4, z)] for z in (0.0, obj.size[2])])
                _, depth = project_points(corners, d["intrinsics"][c], d["cam_to_ego"][c])
                if (depth < 0).all():
                    assert not (d["rendering"].ids[c] == k + 1).any(), (index, c, obj.cls)


def test_projecting_an_object_centre_with_the_sample_calibration_hits_its_pixels():
    """intrinsics and cam_to_ego of the sample are exactly what the renderer used (jitter included)."""
    ds = make(n=6)
    hits = 0
    for c, name in enumerate(ds.cameras):
        d0 = ds.render_details(c)  # any sample: its jittered calibration
        k, pose = d0["intrinsics"][c].astype(np.float64), d0["cam_to_ego"][c].astype(np.float64)
        axis = pose[:3, :3] @ np.array([0.0, 0.0, 1.0])  # optical axis in the ego frame
        yaw = math.atan2(axis[1], axis[0])
        centre = pose[:3, 3] + 14.0 * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        car = SceneObject("truck", (centre[0], centre[1]), yaw + 0.7, (6.0, 2.5, 2.8))
        scene = one_object_scene(car)
        rng = ds.rng(c)
        ds.world(c, rng)  # consume the world's draws: the next draws are this sample's jitter
        d = ds.render_scene(scene, rng)
        np.testing.assert_allclose(d["intrinsics"], d0["intrinsics"])
        np.testing.assert_allclose(d["cam_to_ego"], d0["cam_to_ego"])
        (u, v), depth = [a[0] for a in project_points(np.array([[centre[0], centre[1], 1.4]]), k, pose)]
        assert depth > 0
        assert d["rendering"].ids[c, int(round(v)), int(round(u))] == 1, name
        hits += 1
    assert hits == 6


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(rig="tricycle"), "unknown rig"),
        (dict(cameras=[]), "cameras is empty"),
        (dict(cameras=["CAM_ROOF"]), "not in rig"),
        (dict(image_size=(50, 120)), "multiples of the encoder stride 8"),
        (dict(image_size=(128, 120)), "fewer than the 128 requested"),
        (dict(n=-1), "num_samples must be an integer >= 0"),
        (dict(split="holdout"), "split must be one of"),
        (dict(min_visibility=0), "min_visibility"),
        (dict(scene={"vehicles": (5, 2)}), "vehicles"),
        (dict(scene={"wheels": 4}), "unknown scene options"),
    ],
)
def test_bad_arguments_fail_with_a_clear_message(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_five_camera_rig_and_a_camera_subset():
    ds = make(rig="five_camera")
    assert "CAM_BACK" not in ds.cameras and len(ds.cameras) == 5
    check_sample(ds[0], num_cameras=5)
    ds = make(cameras=["CAM_FRONT", "CAM_BACK"])
    assert ds[0]["images"].shape[0] == 2
    raised, nominal = make(rig="raised", calibration_jitter=False), make(calibration_jitter=False)
    dz = raised[0]["cam_to_ego"][:, 2, 3] - nominal[0]["cam_to_ego"][:, 2, 3]
    assert torch.allclose(dz, torch.full((6,), 0.6))


def test_mosaic_plots_forward_up_and_left_on_the_left(tmp_path):
    from lara.data.simscenes.mosaic import bev_to_image, main

    ds = make()
    ahead_left = ds.render_scene(one_object_scene(SceneObject("car", (15.0, 10.0), 0.0, (4.0, 2.0, 1.6))))
    rows, cols = np.nonzero(bev_to_image(ahead_left["vehicle"]))
    assert rows.max() < 50 and cols.max() < 50  # top-left quadrant of the 100 x 100 picture
    out = tmp_path / "m.png"
    main([str(out), "--image-size", "56", "120", "--small", str(tmp_path / "s.png")])
    import cv2

    assert cv2.imread(str(out)).shape[0] == 112 and cv2.imread(str(tmp_path / "s.png")).shape[1] == 900


def _ray_cast_depth(scene: Scene, k: np.ndarray, pose: np.ndarray, hw) -> np.ndarray:
    """Depth z [H, W] by casting each pixel's ray against every part box (slab test) and the ground:
    the nearest hit, computed without the renderer's buffer or painter's order."""
    from lara.data.simscenes.objects import object_parts

    h, w = hw
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(k).T @ pose[:3, :3].T  # ego, z_cam = 1
    origin = pose[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        best = np.where(rays[:, 2] < 0, -origin[2] / rays[:, 2], np.inf)  # the ground z = 0
        for obj in scene.objects:
            c, s = math.cos(obj.yaw), math.sin(obj.yaw)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            for (ox, oy, oz), (pl, pw, ph), _ in object_parts(obj.cls, obj.size, obj.colour):
                centre = np.array([obj.center[0] + c * ox - s * oy, obj.center[1] + s * ox + c * oy, oz])
                o, r = rot.T @ (origin - centre), rays @ rot  # the part's frame
                lo, hi = np.array([-pl / 2, -pw / 2, 0.0]), np.array([pl / 2, pw / 2, ph])
                t1, t2 = (lo - o) / r, (hi - o) / r
                t_in, t_out = np.nanmax(np.minimum(t1, t2), 1), np.nanmin(np.maximum(t1, t2), 1)
                hit = (t_out >= t_in) & (t_in > 0)
                best = np.where(hit & (t_in < best), t_in, best)
    return best.reshape(h, w)


def test_the_depth_of_each_pixel_is_where_its_ray_first_meets_the_scene():
    """Rendering.depth (the planes of the buffer's quads) against an independent ray cast, on a full
    scene, every camera. They differ where the rasteriser and the pixel's centre ray disagree on
    which surface a pixel shows: polygon edges, between objects and between the parts of one object
    (measured on samples 0-2: 93-96 % of all pixels agree, 97-99 % of those inside an object or the
    background). A wrong plane or frame agrees almost nowhere."""
    import cv2

    ds = make(n=1)
    d = ds.render_details(0, depth=True)
    depth, ids = d["rendering"].depth, d["rendering"].ids
    assert depth.shape == ids.shape and depth.dtype == np.float32
    agree = inner_agree = total = inner_total = 0
    for c in range(len(ds.cameras)):
        ref = _ray_cast_depth(d["scene"], d["intrinsics"][c].astype(np.float64),
                              d["cam_to_ego"][c].astype(np.float64), depth.shape[1:])
        ok = (np.isinf(ref) & np.isinf(depth[c])) | np.isclose(depth[c], ref, rtol=1e-3, atol=1e-3)
        block = np.ones((3, 3), np.uint8)  # pixels whose 3 x 3 neighbours show the same object (or none)
        inner = cv2.dilate(ids[c].astype(np.float32), block) == cv2.erode(ids[c].astype(np.float32), block)
        agree, total = agree + int(ok.sum()), total + ok.size
        inner_agree, inner_total = inner_agree + int(ok[inner].sum()), inner_total + int(inner.sum())
        assert np.isfinite(depth[c][ids[c] > 0]).all() and (depth[c] > 0).all()  # an object pixel has a depth
    assert agree / total > 0.92 and inner_agree / inner_total > 0.95, (agree / total, inner_agree / inner_total)
