"""Export SimScenes worlds as a nuScenes dataroot, to test the nuScenes pipeline against known boxes.

    python -m lara.data.simscenes.export OUT --scenes 2 --samples-per-scene 4 [--image-size 900 1600]
        [--version v1.0-mini] [--seed 0] [--step 5.0] [--rig nuscenes]

What OUT holds (official nuScenes schema, readable with plain json):
- OUT/<version>/*.json: the 13 tables (attribute, calibrated_sensor, category, ego_pose,
  instance, log, map, sample, sample_annotation, sample_data, scene, sensor, visibility);
- OUT/samples/CAM_*/<name>.jpg: the keyframe images (H x W as given; calibrated_sensor's
  camera_intrinsic is for the images as stored, sample_data has their width and height);
- OUT/samples/LIDAR_TOP/<name>.pcd.bin: empty files (no lidar is simulated; the LIDAR_TOP
  sample_data exists because the nuScenes label frame is its ego pose);
- OUT/maps/<map token>.png: the drivable area of each scene in the global frame, with the
  v1.0 semantic-prior convention read by the devkit's MapMask: 10 px/m, uint8 255 = drivable,
  0 elsewhere, global (x, y) m at pixel (col, row) = (x / 0.1, H - y / 0.1) (origin at the
  image's bottom-left corner);
- OUT/<version>/simscenes_splits.json: {"mini_train": [scene names], "mini_val": [...]}.

Conventions: one log, one map and one calibration per scene (the rig jittered once per scene as
SimScenes jitters it per sample); every sensor of a sample shares the sample's timestamp and ego
pose (one ego_pose record per sample_data record, as in nuScenes). The ego drives `step` m along
its lane between samples (2 Hz timestamps); the world is static and placed in the global frame
by a per-scene rotation and offset, so ego poses are never the identity. Annotations: every
object with a nuScenes category (vehicles, pedestrians, barriers, cones; poles, trees and
buildings are background as in nuScenes) in every sample of its scene; translation = box centre
(z = h / 2) in the global frame, size = [w, l, h], rotation = wxyz yaw quaternion, visibility
token from the rendering of that sample (all 6 views, object-id buffer), num_lidar_pts = its
visible pixels (a stand-in: there are no points), attributes vehicle.parked / pedestrian.standing.

Scene names and splits: scene i is named after the v1.0-mini scenes in the order scene-0061
(mini_train), scene-0103 (mini_val), scene-0553, scene-0916 (mini_val), scene-0655, scene-0757,
scene-0796, scene-1077, scene-1094, scene-1100 (all mini_train), so with version v1.0-mini and
2 or more scenes the official mini_train / mini_val splits both hold exported scenes; scenes past
the tenth are named scene-sim-NNNN and listed in simscenes_splits.json (every fifth in mini_val).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from pathlib import Path

import cv2
import numpy as np

from lara.data.simscenes.labels import visibility_tokens
from lara.data.simscenes.layout import SceneOptions, generate_world
from lara.data.simscenes.objects import CLASSES
from lara.data.simscenes.renderer import render
from lara.data.simscenes.rig import Jitter, rig_cameras, rig_specs
from lara.geometry import matrix_to_quaternion, rotation_z

TABLES = ("attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map", "sample",
          "sample_annotation", "sample_data", "scene", "sensor", "visibility")
MINI_NAMES = ("scene-0061", "scene-0103", "scene-0553", "scene-0916", "scene-0655", "scene-0757", "scene-0796",
              "scene-1077", "scene-1094", "scene-1100")
MINI_VAL = ("scene-0103", "scene-0916")
EXPORT_SPLIT_ID = 3  # random streams distinct from the train / val / test splits (0, 1, 2)
MAP_RESOLUTION = 0.1  # m per map pixel (nuScenes v1.0 semantic prior)
LIDAR_TRANSLATION = (0.943713, 0.0, 1.84023)  # nuScenes LIDAR_TOP mount, rotated -90 degrees about z
CATEGORIES = (
    "human.pedestrian.adult", "human.pedestrian.child", "human.pedestrian.wheelchair", "human.pedestrian.stroller",
    "human.pedestrian.personal_mobility", "human.pedestrian.police_officer", "human.pedestrian.construction_worker",
    "animal", "vehicle.car", "vehicle.motorcycle", "vehicle.bicycle", "vehicle.bus.bendy", "vehicle.bus.rigid",
    "vehicle.truck", "vehicle.construction", "vehicle.emergency.ambulance", "vehicle.emergency.police",
    "vehicle.trailer", "movable_object.barrier", "movable_object.trafficcone", "movable_object.pushable_pullable",
    "movable_object.debris", "static_object.bicycle_rack",
)
ATTRIBUTES = ("vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider", "cycle.without_rider",
              "pedestrian.sitting_lying_down", "pedestrian.standing", "pedestrian.moving")
VISIBILITY = (("1", "v0-40", "0 and 40%"), ("2", "v40-60", "40 and 60%"), ("3", "v60-80", "60 and 80%"),
              ("4", "v80-100", "80 and 100%"))


def token(*parts) -> str:
    """A deterministic 32-hex-digit token, like nuScenes tokens."""
    return hashlib.md5("/".join(str(p) for p in parts).encode()).hexdigest()


def scene_name(i: int) -> str:
    return MINI_NAMES[i] if i < len(MINI_NAMES) else f"scene-sim-{i:04d}"


def quaternion_of_yaw(yaw: float) -> list:
    return [float(v) for v in matrix_to_quaternion(rotation_z(yaw))]


class ExportedScene:
    """One exported scene: its world, calibration and global placement (recomputable from the seed)."""

    def __init__(self, seed: int, index: int, samples: int, step: float, image_size, rig: str, options: SceneOptions):
        rng = np.random.default_rng(np.random.SeedSequence([seed, EXPORT_SPLIT_ID, index]))
        self.world = generate_world(rng, options, path_length=step * (samples - 1))
        self.specs = rig_specs(rig)
        self.intrinsics, self.cam_to_ego = rig_cameras(self.specs, image_size, rng, Jitter())
        self.rng = rng  # then drives the image noise, sample after sample
        # The world frame in the global frame: rotation theta, offset to the map's middle.
        reach = options.placement_range + step * samples + 60.0
        self.map_size = 2.0 * reach  # m: the map square, global coordinates 0 .. map_size
        self.theta = float(rng.uniform(-math.pi, math.pi))
        self.offset = np.array([reach, reach])
        self.steps = [step * k for k in range(samples)]

    def to_global(self, xy) -> np.ndarray:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.asarray(xy, dtype=np.float64) @ np.array([[c, -s], [s, c]]).T + self.offset

    def ego_pose(self, k: int) -> tuple[np.ndarray, float]:
        """Global (x, y) and yaw of the ego at sample k."""
        x, y, yaw = self.world.ego_pose(self.steps[k])
        return self.to_global([x, y]), yaw + self.theta


def export(out: Path, scenes: int, samples_per_scene: int, image_size=(900, 1600), version: str = "v1.0-mini",
           seed: int = 0, step: float = 5.0, rig: str = "nuscenes", scene_options=None, jpeg_quality: int = 90) -> dict:
    """Write the dataroot; returns the tables (dict of lists)."""
    if scenes < 1 or samples_per_scene < 1:
        raise ValueError(f"need at least 1 scene and 1 sample per scene, got {scenes} and {samples_per_scene}")
    options = SceneOptions.from_mapping(scene_options)
    out = Path(out)
    (out / version).mkdir(parents=True, exist_ok=True)
    (out / "maps").mkdir(exist_ok=True)
    h, w = image_size
    t = {name: [] for name in TABLES}
    t["category"] = [{"token": token("category", n), "name": n, "description": n} for n in CATEGORIES]
    t["attribute"] = [{"token": token("attribute", n), "name": n, "description": n} for n in ATTRIBUTES]
    t["visibility"] = [{"token": k, "level": lev, "description": f"visibility of whole object is between {d}"}
                       for k, lev, d in VISIBILITY]
    channels = [s.name for s in rig_specs(rig)] + ["LIDAR_TOP"]
    t["sensor"] = [{"token": token("sensor", c), "channel": c, "modality": "lidar" if c == "LIDAR_TOP" else "camera"}
                   for c in channels]
    for c in channels:
        (out / "samples" / c).mkdir(parents=True, exist_ok=True)
    splits = {"mini_train": [], "mini_val": []}

    for si in range(scenes):
        sc = ExportedScene(seed, si, samples_per_scene, step, image_size, rig, options)
        name = scene_name(si)
        splits["mini_val" if name in MINI_VAL or (si >= len(MINI_NAMES) and si % 5 == 4) else "mini_train"].append(name)
        log_token, scene_token, map_token = token("log", seed, si), token("scene", seed, si), token("map", seed, si)
        t["log"].append({"token": log_token, "logfile": f"simscenes-{seed}-{si:04d}", "vehicle": "sim",
                         "date_captured": "2022-12-20", "location": f"simscenes-{seed}-{si:04d}"})
        t["map"].append({"token": map_token, "category": "semantic_prior", "filename": f"maps/{map_token}.png",
                         "log_tokens": [log_token]})
        _write_map(out / "maps" / f"{map_token}.png", sc)
        calib = {}
        for c, spec in enumerate(sc.specs):
            calib[spec.name] = token("calib", seed, si, spec.name)
            t["calibrated_sensor"].append({
                "token": calib[spec.name], "sensor_token": token("sensor", spec.name),
                "translation": [float(v) for v in sc.cam_to_ego[c][:3, 3]],
                "rotation": [float(v) for v in matrix_to_quaternion(sc.cam_to_ego[c][:3, :3])],
                "camera_intrinsic": sc.intrinsics[c].tolist()})
        calib["LIDAR_TOP"] = token("calib", seed, si, "LIDAR_TOP")
        t["calibrated_sensor"].append({
            "token": calib["LIDAR_TOP"], "sensor_token": token("sensor", "LIDAR_TOP"),
            "translation": list(LIDAR_TRANSLATION), "rotation": quaternion_of_yaw(-math.pi / 2),
            "camera_intrinsic": []})

        sample_tokens = [token("sample", seed, si, k) for k in range(samples_per_scene)]
        annotated = [k for k, o in enumerate(sc.world.scene.objects) if CLASSES[o.cls].category is not None]
        ann_tokens = {(k, j): token("ann", seed, si, k, j) for k in range(samples_per_scene) for j in annotated}
        for j in annotated:
            obj = sc.world.scene.objects[j]
            t["instance"].append({
                "token": token("instance", seed, si, j), "category_token": token("category", CLASSES[obj.cls].category),
                "nbr_annotations": samples_per_scene, "first_annotation_token": ann_tokens[(0, j)],
                "last_annotation_token": ann_tokens[(samples_per_scene - 1, j)]})
        for k in range(samples_per_scene):
            timestamp = 1_600_000_000_000_000 + si * 100_000_000 + k * 500_000
            (ex, ey), eyaw = sc.ego_pose(k)
            x, y, yaw = sc.world.ego_pose(sc.steps[k])
            rendering = render(sc.world.scene.transformed(x, y, yaw), sc.intrinsics, sc.cam_to_ego, image_size,
                               sc.rng, count_all=True)
            vis = visibility_tokens(rendering)
            t["sample"].append({"token": sample_tokens[k], "timestamp": timestamp, "scene_token": scene_token,
                                "prev": sample_tokens[k - 1] if k else "",
                                "next": sample_tokens[k + 1] if k + 1 < samples_per_scene else ""})
            for c, channel in enumerate(channels):
                sd_token = token("sample_data", seed, si, k, channel)
                stem = f"simscenes-{seed}-{si:04d}__{channel}__{timestamp}"
                if channel == "LIDAR_TOP":
                    filename = f"samples/{channel}/{stem}.pcd.bin"
                    (out / filename).write_bytes(b"")
                    size = {"fileformat": "pcd", "width": 0, "height": 0}
                else:
                    filename = f"samples/{channel}/{stem}.jpg"
                    cv2.imwrite(str(out / filename), cv2.cvtColor(rendering.images[c], cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
                    size = {"fileformat": "jpg", "width": w, "height": h}
                t["ego_pose"].append({"token": sd_token, "timestamp": timestamp,
                                      "translation": [float(ex), float(ey), 0.0], "rotation": quaternion_of_yaw(eyaw)})
                t["sample_data"].append({
                    "token": sd_token, "sample_token": sample_tokens[k], "ego_pose_token": sd_token,
                    "calibrated_sensor_token": calib[channel], "timestamp": timestamp, **size, "filename": filename,
                    "is_key_frame": True,
                    "prev": token("sample_data", seed, si, k - 1, channel) if k else "",
                    "next": token("sample_data", seed, si, k + 1, channel) if k + 1 < samples_per_scene else ""})
            for j in annotated:
                obj = sc.world.scene.objects[j]
                (gx, gy) = sc.to_global(obj.center)
                length, width, height = obj.size
                attribute = ("vehicle.parked" if obj.vehicle else "pedestrian.standing" if obj.cls == "pedestrian"
                             else None)
                t["sample_annotation"].append({
                    "token": ann_tokens[(k, j)], "sample_token": sample_tokens[k],
                    "instance_token": token("instance", seed, si, j), "visibility_token": str(int(vis[j])),
                    "attribute_tokens": [token("attribute", attribute)] if attribute else [],
                    "translation": [float(gx), float(gy), height / 2], "size": [width, length, height],
                    "rotation": quaternion_of_yaw(obj.yaw + sc.theta),
                    "prev": ann_tokens[(k - 1, j)] if k else "",
                    "next": ann_tokens[(k + 1, j)] if k + 1 < samples_per_scene else "",
                    "num_lidar_pts": int(rendering.visible_pixels[j]), "num_radar_pts": 0})
        t["scene"].append({"token": scene_token, "log_token": log_token, "nbr_samples": samples_per_scene,
                           "first_sample_token": sample_tokens[0], "last_sample_token": sample_tokens[-1],
                           "name": name, "description": f"SimScenes {sc.world.scene.description}"})
    for name, records in t.items():
        (out / version / f"{name}.json").write_text(json.dumps(records, indent=0))
    (out / version / "simscenes_splits.json").write_text(json.dumps(splits, indent=1))
    return t


def _write_map(path: Path, sc: ExportedScene) -> None:
    """Drivable area in the global frame, devkit MapMask pixel convention (see module docstring)."""
    size = int(math.ceil(sc.map_size / MAP_RESOLUTION))
    mask = np.zeros((size, size), dtype=np.uint8)
    for poly in sc.world.scene.drivable:
        g = sc.to_global(poly)
        pix = np.stack([g[:, 0] / MAP_RESOLUTION, size - g[:, 1] / MAP_RESOLUTION], axis=1)
        cv2.fillConvexPoly(mask, np.round(pix * 16).astype(np.int32), 255, shift=4)
    cv2.imwrite(str(path), mask)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--samples-per-scene", type=int, default=4)
    parser.add_argument("--image-size", type=int, nargs=2, default=(900, 1600), metavar=("H", "W"))
    parser.add_argument("--version", default="v1.0-mini")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--step", type=float, default=5.0, help="metres the ego drives between samples")
    parser.add_argument("--rig", default="nuscenes")
    args = parser.parse_args(argv)
    t = export(args.out, args.scenes, args.samples_per_scene, tuple(args.image_size), args.version, args.seed,
               args.step, args.rig)
    print(f"wrote {args.out}: {len(t['scene'])} scenes, {len(t['sample'])} samples, "
          f"{len(t['sample_annotation'])} annotations")


if __name__ == "__main__":
    main()
