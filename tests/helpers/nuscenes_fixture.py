"""The real nuScenes v1.0-mini fixture, read in place: where it is, and a writable dataroot over it.

The fixture is not in the repository (nuScenes' licence is non-commercial). Tests find it through
one setting, the environment variable LARA_NUSCENES_FIXTURE (default: ../shared/data/nuscenes-fixture
beside the repository). Without it the tests that read it skip, saying how to get it;
LARA_REQUIRE_FIXTURE=1 (set by CI, .ci/run) turns that skip into a failure.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from helpers.config import REPO

SHARED = REPO.parent / "shared"
FIXTURE = Path(os.environ.get("LARA_NUSCENES_FIXTURE") or SHARED / "data" / "nuscenes-fixture").resolve()
KEYFRAME = "ca9a282c9e77460f8360f564131a8af5"  # scene-0061, mini_train: the fixture's one complete keyframe


def require_fixture() -> Path:
    """The fixture's folder; skips the calling test (fails it under LARA_REQUIRE_FIXTURE=1) when absent."""
    required = os.environ.get("LARA_REQUIRE_FIXTURE", "0")
    if required not in ("0", "1"):
        raise ValueError(f"LARA_REQUIRE_FIXTURE must be 0 or 1, got {required!r}")
    if (FIXTURE / "v1.0-mini").is_dir():
        return FIXTURE
    reason = (
        f"nuScenes fixture not found at {FIXTURE}. It is a small nuScenes v1.0-mini sample kept out of the "
        f"repository (non-commercial licence): copy the shared folder's data/nuscenes-fixture (its SOURCE.md "
        f"says where every file comes from) and set LARA_NUSCENES_FIXTURE to it, or put shared/ beside the repository"
    )
    if required == "1":
        pytest.fail(f"LARA_REQUIRE_FIXTURE=1 and the {reason}", pytrace=False)
    pytest.skip(reason)


def make_dataroot(root: Path) -> Path:
    """A writable dataroot over the fixture: tables copied (+ empty sample_annotation), data linked.

    The fixture lacks sample_annotation.json; a test may add files here without touching the fixture.
    """
    fixture = require_fixture()
    root.mkdir(parents=True, exist_ok=True)
    tables = root / "v1.0-mini"
    shutil.copytree(fixture / "v1.0-mini", tables)
    tables.chmod(0o755)
    for f in tables.iterdir():
        f.chmod(0o644)
    (tables / "sample_annotation.json").write_text("[]")
    # Real folders of per-file links, so that tests can add files.
    for f in fixture.glob("samples/*/*"):
        (root / f.relative_to(fixture)).parent.mkdir(parents=True, exist_ok=True)
        (root / f.relative_to(fixture)).symlink_to(f)
    (root / "maps").mkdir()
    for f in fixture.glob("maps/*.png"):
        (root / "maps" / f.name).symlink_to(f)
    return root
