"""Label-cache prepare time and size, one core: table load, then labels per grid and task set.

    python -m lara.data.simscenes.export /tmp/sim1000 --scenes 10 --samples-per-scene 100 --image-size 90 160 --step 1
    OMP_NUM_THREADS=1 python benchmarks/bench_prepare.py /tmp/sim1000 --version v1.0-mini

Each configuration is prepared into a fresh temporary cache folder (removed afterwards).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from lara.data.nuscenes import prepare  # noqa: E402
from lara.data.nuscenes.schema import NuScenesTables  # noqa: E402
from lara.geometry import BevGrid  # noqa: E402

GRIDS = {"setting1": BevGrid(-50.0, 50.0, -25.0, 25.0, 0.25), "setting2": BevGrid(-50.0, 50.0, -50.0, 50.0, 0.5)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataroot", type=Path)
    parser.add_argument("--version", default="v1.0-mini")
    args = parser.parse_args()

    start = time.perf_counter()
    tables = NuScenesTables(args.dataroot, args.version)
    n = sum(1 for _ in tables.samples(("CAM_FRONT",)))
    print(f"tables: {time.perf_counter() - start:.2f} s to load and index ({n} keyframes)")
    for grid_name, grid in GRIDS.items():
        for tasks in (["vehicle"], ["vehicle", "drivable"]):
            folder = Path(tempfile.mkdtemp(prefix="bench_prepare_"))
            try:
                r = prepare(args.dataroot, args.version, grid, cache_dir=folder, tasks=tasks, progress=False)
                index = (folder / "index.json").stat().st_size
                per_k = 1000.0 / r.samples
                print(
                    f"{grid_name} {'+'.join(tasks):17s} {r.samples} keyframes in {r.seconds:6.1f} s "
                    f"-> {r.seconds * per_k:6.1f} s and {(r.label_bytes + index) * per_k / 1e6:5.2f} MB per 1,000 "
                    f"(labels {r.label_bytes * per_k / 1e6:.2f} MB, index {index * per_k / 1e6:.2f} MB)"
                )
            finally:
                shutil.rmtree(folder)


if __name__ == "__main__":
    main()
