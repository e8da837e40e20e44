"""Hand-made run records: a metrics.json as training writes it, for the report and findings tests."""

from __future__ import annotations

import json
from pathlib import Path


def write_run(root: Path, overrides: list[str], iou: float | None, status: str = "ok",
              sweep_name: str = "input_embeddings", error: str | None = None, steps: int = 2500,
              extra: dict | None = None) -> Path:
    """root/<overrides joined by commas>/metrics.json with best val/iou `iou` (a fraction; None: no
    result); `extra`: more keys of the record (e.g. torch_threads)."""
    run_dir = root / ",".join(overrides)
    run_dir.mkdir(parents=True)
    metrics = {
        "status": status,
        "error": error,
        "overrides": overrides,
        "sweep_name": sweep_name,
        "best": None if iou is None else {"val/iou": iou, "val/iou_vis40": iou + 0.02},
        "final": None if iou is None else {"val/iou": iou - 0.01},
        "test": None,
        "global_step": None if iou is None else steps,
        **(extra or {}),
    }
    (run_dir / "metrics.json").write_text(json.dumps(metrics))
    return run_dir
