"""Per-core image path benchmark: decode + resize + crop of one nuScenes sample (6 JPEGs 1600 x 900 -> 224 x 480).

    OMP_NUM_THREADS=1 python benchmarks/bench_images.py [--dataroot ../shared/data/nuscenes-fixture] [--repeats 5]

Ways compared (lara.data.nuscenes.images.load_image):
  pil_bicubic  the official LaRa code: PIL full decode, bicubic resize, crop
  cv2_full     OpenCV full decode, INTER_AREA
  cv2_reduced  OpenCV half-size DCT decode (IMREAD_REDUCED_COLOR_2), INTER_AREA (the default)
Each JPEG is read from disk every time (page cache warm after the first pass), single thread.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402

from lara.data.nuscenes.images import METHODS, load_image  # noqa: E402
from lara.paths import REPO  # noqa: E402

cv2.setNumThreads(1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataroot", default=str(REPO.parent / "shared" / "data" / "nuscenes-fixture"))
    parser.add_argument("--repeats", type=int, default=5, help="passes over all images per method")
    args = parser.parse_args()
    images = sorted(Path(args.dataroot).glob("samples/CAM_*/*.jpg"))
    if not images:
        raise SystemExit(f"no samples/CAM_*/*.jpg under {args.dataroot}")
    print(f"{len(images)} JPEGs ({len(images) / 6:g} samples of 6 cameras), 1 thread, best of {args.repeats} passes")
    results = {}
    for method in METHODS:
        for path in images:  # warm-up: page cache, lazy imports
            load_image(path, (900, 1600), (224, 480), method)
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            for path in images:
                load_image(path, (900, 1600), (224, 480), method)
            best = min(best, time.perf_counter() - start)
        per_image = best / len(images)
        results[method] = 1.0 / (6 * per_image)
        print(f"{method:12s} {per_image * 1e3:6.1f} ms/image  {results[method]:6.2f} samples/s per core")
    print(f"cv2_reduced is {results['cv2_reduced'] / results['pil_bicubic']:.2f}x the official pil_bicubic path")


if __name__ == "__main__":
    main()
