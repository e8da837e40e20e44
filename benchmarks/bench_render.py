"""SimScenes render speed on one core, and class / visibility statistics.

    python benchmarks/bench_render.py                 # speed at 56 x 120 and 224 x 480, stats over 1000 samples
    python benchmarks/bench_render.py --num 200 --speed-samples 50

Speed counts everything __getitem__ does without a cache (world generation, 6-camera
rendering, visibility, labels, normalisation to tensors), in this one process with one thread.
Statistics are over the train split at the CPU default resolution and grid.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from lara.data.simscenes import SimScenes  # noqa: E402
from lara.data.simscenes.objects import CLASSES  # noqa: E402


def speed(image_size, samples: int) -> float:
    ds = SimScenes("train", samples + 2, seed=123, image_size=image_size, tasks=("vehicle", "drivable"))
    ds[0], ds[1]  # warm up (imports, caches)
    start = time.perf_counter()
    for i in range(2, samples + 2):
        ds[i]
    return samples / (time.perf_counter() - start)


def statistics(num: int, image_size) -> None:
    ds = SimScenes("train", num, seed=0, image_size=image_size, tasks=("vehicle", "drivable"))
    grid = ds.grid
    all_classes, grid_classes = Counter(), Counter()
    tokens_all, tokens_grid = Counter(), Counter()
    layouts, lightings = Counter(), Counter()
    vehicle_cells = drivable_cells = 0
    vehicles_in_grid = []
    for i in range(num):
        d = ds.render_details(i)
        scene = d["scene"]
        layouts[scene.description["layout"]] += 1
        lightings[scene.description["lighting"]] += 1
        n_grid = 0
        for k, obj in enumerate(scene.objects):
            all_classes[obj.cls] += 1
            x, y = obj.center
            inside = grid.x_min <= x < grid.x_max and grid.y_min <= y < grid.y_max
            if inside:
                grid_classes[obj.cls] += 1
            if obj.vehicle:
                tokens_all[int(d["object_tokens"][k])] += 1
                if inside:
                    tokens_grid[int(d["object_tokens"][k])] += 1
                    n_grid += 1
        vehicles_in_grid.append(n_grid)
        vehicle_cells += int(d["vehicle"].sum())
        drivable_cells += int(d["drivable"].sum())
    cells = num * grid.shape[0] * grid.shape[1]
    print(f"\nstatistics over {num} train samples ({image_size[0]} x {image_size[1]}, grid {grid.shape}):")
    print(f"  layouts:   {dict(sorted(layouts.items()))}")
    print(f"  lightings: {dict(sorted(lightings.items()))}")
    print(f"  {'class':22s} {'all':>7s} {'in grid':>8s}  vehicle")
    for name in CLASSES:
        print(f"  {name:22s} {all_classes[name]:7d} {grid_classes[name]:8d}  {CLASSES[name].vehicle}")
    for label, counter in (("all vehicles", tokens_all), ("vehicles in grid", tokens_grid)):
        total = sum(counter.values())
        shares = ", ".join(f"{t}: {counter[t]} ({100 * counter[t] / max(total, 1):.1f} %)" for t in (1, 2, 3, 4))
        print(f"  visibility tokens, {label} ({total}): {shares}")
    print(f"  vehicles per sample in grid: mean {np.mean(vehicles_in_grid):.1f}, "
          f"min {np.min(vehicles_in_grid)}, max {np.max(vehicles_in_grid)}")
    print(f"  cells: vehicle {100 * vehicle_cells / cells:.2f} %, drivable {100 * drivable_cells / cells:.1f} %")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num", type=int, default=1000, help="samples for the statistics (0: none)")
    parser.add_argument("--speed-samples", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    for size, n in (((56, 120), args.speed_samples), ((224, 480), max(args.speed_samples // 4, 5))):
        rate = speed(size, n)
        print(f"render speed, one core, {size[0]} x {size[1]}, 6 cameras: {rate:.1f} samples/s ({1000 / rate:.1f} ms/sample)")
    if args.num:
        statistics(args.num, (56, 120))


if __name__ == "__main__":
    main()
