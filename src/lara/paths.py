"""The checkout's own folders, for the code that reads its configs and sweep files.

The package runs from a checkout (`pip install -e .`): conf/ and sweeps/ are not packaged.
"""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # src/lara/paths.py -> the checkout
CONF_DIR = REPO / "conf"  # Hydra's config tree
SWEEPS_DIR = REPO / "sweeps"  # one YAML per sweep (sweep=<name>)
