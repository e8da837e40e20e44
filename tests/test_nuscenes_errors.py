"""Bad nuScenes input gives a clear error naming the path, and never a half-written cache."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf.errors import MissingMandatoryValue

from helpers import FIXTURE, compose, make_dataroot
from lara.data.nuscenes import NuScenesDataModule, prepare
from lara.data.nuscenes import cache as cache_module
from lara.data.nuscenes.cache import CacheMismatch
from lara.geometry import BevGrid

GRID = BevGrid(-10.0, 10.0, -10.0, 10.0, 0.5)  # small: vehicle-only tests need no map decoding


def module(root, **kw):
    kw.setdefault("version", "v1.0-mini")
    kw.setdefault("grid", GRID)
    return NuScenesDataModule(dataroot=root, batch_size=1, **kw)


@pytest.fixture
def root(tmp_path):
    return make_dataroot(tmp_path / "nuscenes")


def test_missing_dataroot_names_the_key():
    cfg = compose(["data=nuscenes"], config_name="prepare")
    with pytest.raises(MissingMandatoryValue, match="data.dataroot"):
        instantiate(cfg.data)


def test_nonexistent_dataroot_names_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / "nope"))):
        module(tmp_path / "nope")


def test_unknown_version_is_refused_with_the_known_ones(root):
    with pytest.raises(ValueError, match=r"data.version='v1.0-maxi' is unknown.*v1.0-mini"):
        module(root, version="v1.0-maxi")


def test_version_folder_missing_names_the_path(root):
    with pytest.raises(FileNotFoundError, match=re.escape(str(root / "v1.0-trainval"))):
        module(root, version="v1.0-trainval").prepare_data()


def test_missing_table_names_the_file(root):
    (root / "v1.0-mini" / "category.json").unlink()
    with pytest.raises(FileNotFoundError, match=re.escape(str(root / "v1.0-mini" / "category.json"))):
        module(root).prepare_cache(progress=False)
    assert not (module(root).cache_dir / "index.json").exists()


def test_missing_image_is_found_by_prepare_and_named(root):
    missing = next(root.glob("samples/CAM_BACK/n015*.jpg"))
    missing.unlink()
    with pytest.raises(FileNotFoundError, match=re.escape(f"missing: {missing}")):
        module(root).prepare_cache(progress=False)


def test_corrupt_and_truncated_jpegs_name_the_file(root, tmp_path):
    dm = module(root)
    dm.prepare_cache(progress=False)
    ds = dm.dataset("train")
    # Point the one record's CAM_FRONT at a broken copy, as a bad download would leave it.
    front = ds.cameras.index("CAM_FRONT")
    good = (FIXTURE / ds.filenames[0][front]).read_bytes()
    for name, data in (("garbage.jpg", b"\xff\xd8" + os.urandom(5000) + b"\xff\xd9"), ("truncated.jpg", good[: len(good) // 2])):
        broken = root / "samples" / "CAM_FRONT" / name
        broken.parent.mkdir(exist_ok=True)
        broken.write_bytes(data)
        ds.filenames[0][front] = str(broken.relative_to(root))
        with pytest.raises(ValueError, match=name):
            ds[0]


def test_cache_for_another_grid_or_version_is_refused_naming_the_path(root):
    cache = root / "my_cache"
    module(root, cache_dir=cache).prepare_cache(progress=False)
    other_grid = module(root, cache_dir=cache, grid=BevGrid(-50.0, 50.0, -50.0, 50.0, 0.5))
    with pytest.raises(CacheMismatch, match=re.escape(str(cache / 'index.json')) + ".*grid"):
        other_grid.prepare_data()
    with pytest.raises(CacheMismatch, match=re.escape(str(cache / 'index.json')) + ".*grid"):
        other_grid.prepare_cache(progress=False)
    (root / "v1.0-trainval").symlink_to(root / "v1.0-mini")
    with pytest.raises(CacheMismatch, match=re.escape(str(cache / 'index.json')) + ".*version"):
        module(root, cache_dir=cache, version="v1.0-trainval").make_dataset("train")
    # A cache folder missing its index is reported as unfinished, with the command to run.
    (cache / "index.json").unlink()
    with pytest.raises(FileNotFoundError, match=r"did not finish.*src/prepare.py"):
        module(root, cache_dir=cache, auto_prepare=False).prepare_data()


def test_a_crash_while_writing_leaves_no_file_that_looks_valid(root, monkeypatch):
    cache = root / "crash_cache"

    def dies_half_way(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(cache_module.np, "savez_compressed", dies_half_way)
    with pytest.raises(KeyboardInterrupt):
        prepare(root, "v1.0-mini", GRID, cache_dir=cache, progress=False)
    monkeypatch.undo()
    assert sorted(p.name for p in (cache / "labels").iterdir()) == []  # no label file, no temp file
    assert not (cache / "index.json").exists()
    # Running again resumes and finishes; a label file damaged afterwards is recomputed.
    report = prepare(root, "v1.0-mini", GRID, cache_dir=cache, progress=False)
    assert (report.computed, report.reused) == (1, 0)
    label = next((cache / "labels").iterdir())
    label.write_bytes(label.read_bytes()[:20])
    (cache / "index.json").unlink()
    report = prepare(root, "v1.0-mini", GRID, cache_dir=cache, progress=False)
    assert (report.computed, report.reused) == (1, 0)
    report = prepare(root, "v1.0-mini", GRID, cache_dir=cache, progress=False)
    assert (report.computed, report.reused) == (0, 1)
    assert np.load(label)["visibility"].shape == GRID.shape


def test_a_shared_lara_cache_keeps_two_dataroots_of_one_version_apart(tmp_path, monkeypatch):
    """A cache prepared from one dataroot is never read for another one of the same version
    (it once was: the default folder was keyed by version and grid only)."""
    monkeypatch.setenv("LARA_CACHE", str(tmp_path / "shared"))
    first, second = make_dataroot(tmp_path / "a" / "nuscenes"), make_dataroot(tmp_path / "b" / "nuscenes")
    module(first).prepare_cache(progress=False)
    assert module(first).cache_dir.is_relative_to(tmp_path / "shared" / "v1.0-mini")
    assert module(second).cache_dir != module(first).cache_dir
    # The second dataroot has no cache of its own yet: it is built, not borrowed.
    with pytest.raises(FileNotFoundError, match="no label cache index"):
        module(second, auto_prepare=False).prepare_data()
    # Another spelling of the same path (a symlink) finds the same cache.
    (tmp_path / "link").symlink_to(first)
    assert module(tmp_path / "link").cache_dir == module(first).cache_dir
    module(tmp_path / "link", auto_prepare=False).prepare_data()
