"""Cells per vehicle and IoU between the two box rules (lara.data.bev) over SimScenes scenes.

Labels only (no rendering): every vehicle of each scene, token 4, on a grid.
  PYTHONPATH=src python benchmarks/bench_box_raster.py --samples 300
"""

from __future__ import annotations

import argparse

import numpy as np

from lara.data.bev import BoxLabel, vehicle_labels
from lara.data.simscenes.dataset import SimScenes
from lara.geometry import BevGrid


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=300)
    args = ap.parse_args()
    ds = SimScenes(split="train", num_samples=args.samples)
    for res in (0.5, 0.25):
        grid = BevGrid(-50.0, 50.0, -50.0, 50.0, res)
        cells = {"centre": 0, "lss": 0}
        inter = union = cars = 0
        for i in range(args.samples):
            boxes = [BoxLabel(o.footprint(), 4) for o in ds.world(i).scene.objects if o.vehicle]
            cars += len(boxes)
            masks = {r: vehicle_labels(boxes, grid, 1, r)[0].astype(bool) for r in cells}
            for r in cells:
                cells[r] += int(masks[r].sum())
            inter += int((masks["centre"] & masks["lss"]).sum())
            union += int((masks["centre"] | masks["lss"]).sum())
        c, l = cells["centre"] / cars, cells["lss"] / cars
        print(f"{res} m: {cars} vehicles in {args.samples} scenes; cells per vehicle centre {c:.1f}, lss {l:.1f} "
              f"(ratio {l / c:.3f}); IoU(centre, lss) {inter / union:.3f}")


if __name__ == "__main__":
    main()
