"""SimScenes -> nuScenes export, read back with plain json: same boxes, poses, calibrations."""

import json
import math

import cv2
import numpy as np
import pytest

from lara.data.simscenes.export import TABLES, ExportedScene, export, main
from lara.data.simscenes.export import token as token_of
from lara.data.simscenes.layout import SceneOptions
from lara.data.simscenes.objects import CLASSES
from lara.geometry import quaternion_to_matrix, yaw_of_rotation

HW = (112, 200)
SCENES, SAMPLES, STEP = 2, 3, 5.0


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    main([str(out), "--scenes", str(SCENES), "--samples-per-scene", str(SAMPLES), "--image-size", *map(str, HW)])
    tables = {name: json.loads((out / "v1.0-mini" / f"{name}.json").read_text()) for name in TABLES}
    return out, tables


def by_token(records):
    return {r["token"]: r for r in records}


def wrap(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


def test_all_13_tables_and_the_files_they_name_exist(exported):
    out, t = exported
    assert len(TABLES) == 13 and all(isinstance(t[name], list) and t[name] for name in TABLES)
    assert len(t["sample"]) == SCENES * SAMPLES and len(t["sample_data"]) == SCENES * SAMPLES * 7
    for sd in t["sample_data"]:
        assert (out / sd["filename"]).is_file()
        if sd["fileformat"] == "jpg":
            img = cv2.imread(str(out / sd["filename"]))
            assert img.shape[:2] == (sd["height"], sd["width"]) == HW
    for m in t["map"]:
        assert (out / m["filename"]).is_file() and m["category"] == "semantic_prior"
    names = {s["name"] for s in t["scene"]}
    assert names == {"scene-0061", "scene-0103"}  # one in mini_train, one in mini_val
    categories = {c["token"]: c["name"] for c in t["category"]}
    used = {categories[i["category_token"]] for i in t["instance"]}
    assert "vehicle.car" in used and used <= {c.category for c in CLASSES.values()}
    assert {a["visibility_token"] for a in t["sample_annotation"]} <= {"1", "2", "3", "4"}


def test_boxes_poses_and_calibrations_read_back_exactly(exported):
    _, t = exported
    samples, sds, poses = by_token(t["sample"]), t["sample_data"], by_token(t["ego_pose"])
    calib, sensors = by_token(t["calibrated_sensor"]), by_token(t["sensor"])
    instances = by_token(t["instance"])
    categories = {c["token"]: c["name"] for c in t["category"]}
    for si in range(SCENES):
        truth = ExportedScene(0, si, SAMPLES, STEP, HW, "nuscenes", SceneOptions())
        scene = next(s for s in t["scene"] if s["name"] == ("scene-0061", "scene-0103")[si])
        token, k, previous = scene["first_sample_token"], 0, None
        while token:
            lidar = next(sd for sd in sds if sd["sample_token"] == token
                         and sensors[calib[sd["calibrated_sensor_token"]]["sensor_token"]]["channel"] == "LIDAR_TOP")
            pose = poses[lidar["ego_pose_token"]]
            yaw = yaw_of_rotation(quaternion_to_matrix(pose["rotation"]))
            (ex, ey), eyaw = truth.ego_pose(k)
            np.testing.assert_allclose(pose["translation"][:2], [ex, ey], atol=1e-9)
            assert abs(wrap(yaw - eyaw)) < 1e-9
            assert np.linalg.norm(pose["translation"][:2]) > 1.0  # not the identity
            if previous is not None:  # the ego drives about STEP m between samples
                assert abs(np.linalg.norm(np.subtract(pose["translation"], previous)) - STEP) < 0.3
            previous = pose["translation"]
            # Every annotation, back in this ego frame, is the scene's object (centre, heading, size).
            x, y, wyaw = truth.world.ego_pose(truth.steps[k])
            objects = truth.world.scene.transformed(x, y, wyaw).objects
            anns = [a for a in t["sample_annotation"] if a["sample_token"] == token]
            assert anns and len(anns) == sum(CLASSES[o.cls].category is not None for o in objects)
            c, s = math.cos(yaw), math.sin(yaw)
            index_of = {token_of("instance", 0, si, n): n for n in range(len(objects))}
            for a in anns:
                obj = objects[index_of[a["instance_token"]]]
                dx, dy = a["translation"][0] - pose["translation"][0], a["translation"][1] - pose["translation"][1]
                np.testing.assert_allclose([c * dx + s * dy, -s * dx + c * dy], obj.center, atol=1e-6)
                box_yaw = yaw_of_rotation(quaternion_to_matrix(a["rotation"]))
                assert abs(wrap(box_yaw - yaw - obj.yaw)) < 1e-6
                np.testing.assert_allclose(a["size"], [obj.size[1], obj.size[0], obj.size[2]])
                assert a["translation"][2] == pytest.approx(obj.size[2] / 2)
                assert categories[instances[a["instance_token"]]["category_token"]] == CLASSES[obj.cls].category
            # Calibration of every camera: the scene's (jittered) rig, wxyz quaternions.
            for sd in sds:
                if sd["sample_token"] != token or sd["fileformat"] != "jpg":
                    continue
                cs = calib[sd["calibrated_sensor_token"]]
                ci = [spec.name for spec in truth.specs].index(sensors[cs["sensor_token"]]["channel"])
                np.testing.assert_allclose(quaternion_to_matrix(cs["rotation"]), truth.cam_to_ego[ci][:3, :3], atol=1e-9)
                np.testing.assert_allclose(cs["translation"], truth.cam_to_ego[ci][:3, 3], atol=1e-12)
                np.testing.assert_allclose(cs["camera_intrinsic"], truth.intrinsics[ci], atol=1e-12)
            token, k = samples[token]["next"], k + 1
        assert k == SAMPLES


def test_map_mask_marks_the_road_under_the_ego_with_the_devkit_convention(exported):
    out, t = exported
    logs = by_token(t["log"])
    for scene in t["scene"]:
        m = next(m for m in t["map"] if scene["log_token"] in m["log_tokens"])
        assert logs[scene["log_token"]]["location"]
        mask = cv2.imread(str(out / m["filename"]), cv2.IMREAD_GRAYSCALE)
        assert set(np.unique(mask)) == {0, 255}
        first = next(sd for sd in t["sample_data"] if sd["sample_token"] == scene["first_sample_token"])
        x, y = by_token(t["ego_pose"])[first["ego_pose_token"]]["translation"][:2]
        # devkit MapMask: pixel (col, row) = (x / 0.1, H - y / 0.1)
        assert mask[int(round(mask.shape[0] - y / 0.1)), int(round(x / 0.1))] == 255
        assert mask.mean() < 0.6 * 255  # the mask is not simply full


def test_annotation_chains_link_up(exported):
    _, t = exported
    anns = by_token(t["sample_annotation"])
    for inst in t["instance"]:
        chain, token = [], inst["first_annotation_token"]
        while token:
            chain.append(token)
            token = anns[token]["next"]
        assert len(chain) == inst["nbr_annotations"] == SAMPLES and chain[-1] == inst["last_annotation_token"]


def test_export_refuses_an_empty_request(tmp_path):
    with pytest.raises(ValueError, match="at least 1 scene"):
        export(tmp_path, 0, 3)
