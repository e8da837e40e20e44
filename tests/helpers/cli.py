"""The entry points in src/ run as a user runs them: a fresh process, a clean environment."""

from __future__ import annotations

import json
import subprocess
import sys

from helpers.config import REPO


def run_cli(args, cwd, script="train.py", check=True, timeout=600, wandb_mode="disabled"):
    """Run `python src/<script> *args` in cwd; with check, a non-zero exit fails with its output."""
    # PYTHONPATH: the subprocess (and the processes it starts) import this checkout's lara.
    env = {"WANDB_MODE": wandb_mode, "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(cwd),
           "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.run(
        [sys.executable, str(REPO / "src" / script), *args],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} {' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


def only_run_dir(root):
    """The one run folder (the one metrics.json) under root."""
    found = [p.parent for p in root.rglob("metrics.json")]
    assert len(found) == 1, found
    return found[0]


def train_one_step(args, cwd) -> dict:
    """Run train.py with args that take one step; its metrics.json must say ok, step 1."""
    run_cli(args, cwd, timeout=300)
    record = json.loads((only_run_dir(cwd / "outputs") / "metrics.json").read_text())
    assert record["status"] == "ok" and record["global_step"] == 1
    return record
