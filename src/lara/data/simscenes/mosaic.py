"""A picture of one SimScenes sample: the six views in their physical arrangement + BEV labels.

    python -m lara.data.simscenes.mosaic docs/simscenes_mosaic.png [--seed 0] [--index 0]
        [--split train] [--image-size 224 480] [--small docs/simscenes_mosaic_small.png]

Top row: front-left, front, front-right; bottom row: back-left, back, back-right (a view missing
from the rig stays black). Beside them: the vehicle target, the drivable area and the visibility
map (token 1..4 from red to green), forward up and left on the left, the ego as a white box.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from lara.data.batch import NUSCENES_CAMERAS
from lara.data.bev import NO_VEHICLE
from lara.data.simscenes.dataset import SimScenes

TOKEN_COLOURS = {1: (220, 40, 40), 2: (240, 150, 30), 3: (230, 220, 40), 4: (40, 200, 60)}  # RGB


def bev_to_image(mask: np.ndarray) -> np.ndarray:
    """[X, Y] grid -> image rows/cols with forward (+x) up and left (+y) on the left."""
    return mask[::-1, ::-1]


def _panel(rgb: np.ndarray, size: int, title: str, grid, ego=True) -> np.ndarray:
    img = cv2.resize(np.ascontiguousarray(rgb), (size, size), interpolation=cv2.INTER_NEAREST)
    if ego:  # ego footprint (rear axle at the origin, about 4.5 m x 1.9 m)
        x_px = lambda x: (grid.x_max - x) / (grid.x_max - grid.x_min) * size  # noqa: E731
        y_px = lambda y: (grid.y_max - y) / (grid.y_max - grid.y_min) * size  # noqa: E731
        cv2.rectangle(img, (int(y_px(0.95)), int(x_px(3.6))), (int(y_px(-0.95)), int(x_px(-0.9))), (255, 255, 255), -1)
    cv2.putText(img, title, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def make_mosaic(ds: SimScenes, index: int) -> np.ndarray:
    d = ds.render_details(index)
    h, w = ds.image_size
    views = {name: img for name, img in zip(ds.cameras, d["images"])}
    rows = []
    for names in (NUSCENES_CAMERAS[:3], NUSCENES_CAMERAS[3:]):
        row = []
        for name in names:
            img = views.get(name, np.zeros((h, w, 3), np.uint8)).copy()
            cv2.putText(img, name, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
            row.append(img)
        rows.append(np.concatenate(row, axis=1))
    cams = np.concatenate(rows, axis=0)
    size = cams.shape[0] // 2 if cams.shape[0] >= 200 else cams.shape[0]
    vehicle = bev_to_image(d["vehicle"])
    drivable = bev_to_image(d["drivable"])
    vis = bev_to_image(d["visibility"])
    vis_rgb = np.zeros(vis.shape + (3,), np.uint8)
    for token, colour in TOKEN_COLOURS.items():
        vis_rgb[vis == token] = colour
    both = np.where(vehicle[..., None] > 0, np.array([70, 140, 255], np.uint8),
                    np.where(drivable[..., None] > 0, np.array([90, 90, 90], np.uint8), np.array([20, 20, 20], np.uint8)))
    grid = ds.grid
    panels = [
        _panel(np.repeat(vehicle[..., None] * 255, 3, axis=2), size, "vehicle", grid),
        _panel(np.repeat(drivable[..., None] * 200, 3, axis=2), size, "drivable", grid),
        _panel(vis_rgb, size, "visibility 1..4 (red..green)", grid),
        _panel(both.astype(np.uint8), size, "vehicle on drivable", grid),
    ]
    assert (d["visibility"][d["vehicle"] == 1] != NO_VEHICLE).all()
    if size == cams.shape[0] // 2:
        bev = np.concatenate([np.concatenate(panels[:2], 1), np.concatenate(panels[2:], 1)], 0)
    else:
        bev = np.concatenate(panels, 1)
    pad = np.zeros((cams.shape[0], 6, 3), np.uint8)
    return np.concatenate([cams, pad, bev[: cams.shape[0]]], axis=1)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--index", type=int, default=0)
    parser.add_argument("--split", default="train")
    parser.add_argument("--rig", default="nuscenes")
    parser.add_argument("--image-size", type=int, nargs=2, default=(224, 480), metavar=("H", "W"))
    parser.add_argument("--small", type=Path, default=None, help="also write a small copy (900 px wide, 32 levels per channel) for the README")
    args = parser.parse_args(argv)
    ds = SimScenes(split=args.split, num_samples=args.index + 1, seed=args.seed, image_size=args.image_size,
                   tasks=("vehicle", "drivable"), rig=args.rig)
    mosaic = make_mosaic(ds, args.index)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(mosaic, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out} ({mosaic.shape[1]} x {mosaic.shape[0]})")
    if args.small is not None:
        scale = 900 / mosaic.shape[1]
        small = cv2.resize(mosaic, (900, int(round(mosaic.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        small = (small // 8) * 8 + 4  # 32 levels per channel: the PNG stays small (< 150 KB) despite the noise
        cv2.imwrite(str(args.small), cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"wrote {args.small} ({small.shape[1]} x {small.shape[0]})")


if __name__ == "__main__":
    main()
