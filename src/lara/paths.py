"""The checkout's own folders, for the code that reads its configs and sweep files, and its commit.

The package runs from a checkout (`pip install -e .`): conf/ and sweeps/ are not packaged.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # src/lara/paths.py -> the checkout
CONF_DIR = REPO / "conf"  # Hydra's config tree
SWEEPS_DIR = REPO / "sweeps"  # one YAML per sweep (sweep=<name>)


def git_commit(repo: Path = REPO) -> str:
    """The checkout's commit, with `+ uncommitted changes` when its tracked files differ from it.
    Changes under docs/ do not count: they cannot change a measurement, and the pages these tools
    write are among them (a study run right after a report would otherwise call itself dirty)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                                check=True).stdout.strip()
        code_only = ["--", ".", ":(exclude)docs"]
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *code_only], cwd=repo,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return f"{commit} + uncommitted changes" if dirty else commit
