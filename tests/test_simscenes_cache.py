"""SimScenes cache files: checked on every read, damaged ones rendered again, wrong ones refused, rendered once."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from helpers import REPO
from lara.data.simscenes.dataset import CACHE_FORMAT, CacheMismatchError, SimScenes
from lara.geometry import BevGrid

GRID = BevGrid(-10.0, 10.0, -10.0, 10.0, 1.0)


def cached(cache_dir, **kw) -> SimScenes:
    kw = {"split": "val", "num_samples": 3, "image_size": (32, 64), "grid": GRID, "cache_dir": cache_dir,
          "render_processes": 1, "progress": False, **kw}
    return SimScenes(**kw)


@pytest.fixture
def rendered(tmp_path):
    """(path, arrays) of a freshly rendered val cache."""
    ds = cached(tmp_path)
    path = ds.prepare()
    return path, {k: v.copy() for k, v in ds.load().items()}


def assert_same(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for key in a:
        assert np.array_equal(a[key], b[key]), key


def test_a_cache_file_records_what_it_holds(rendered):
    path, _ = rendered
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
    ds = cached(path.parent)
    assert meta == {"format": CACHE_FORMAT, "split": "val", "settings_key": ds.cache_key(), "count": 3}
    assert path.name == f"val-{ds.cache_key()}.npz"


def test_a_truncated_file_is_named_and_rendered_again(rendered, caplog):
    path, arrays = rendered
    with path.open("r+b") as f:
        f.truncate(path.stat().st_size // 2)
    with caplog.at_level("WARNING"):
        again = cached(path.parent).load()
    assert f"SimScenes cache {path} is damaged or unreadable (BadZipFile" in caplog.text
    assert_same(again, arrays)
    assert_same(cached(path.parent).load(), arrays)  # the file on disk is whole again


def test_a_bit_flipped_file_is_named_and_rendered_again(rendered, caplog):
    path, arrays = rendered
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("images.npy")
    offset = info.header_offset + info.compress_size // 2  # well inside the images' bytes
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x10
    path.write_bytes(bytes(data))
    with caplog.at_level("WARNING"):
        again = cached(path.parent).load()
    crc = "BadZipFile: Bad CRC-32 for file 'images.npy'"
    assert f"SimScenes cache {path} is damaged or unreadable ({crc})" in caplog.text
    assert_same(again, arrays)


def test_a_file_without_a_record_is_rendered_again(rendered, caplog):
    path, arrays = rendered
    np.savez(path, **arrays)  # the arrays alone, as the cache was written before CACHE_FORMAT 1
    with caplog.at_level("WARNING"):
        again = cached(path.parent).load()
    assert f"no record of what it holds (written before cache format {CACHE_FORMAT})" in caplog.text
    assert_same(again, arrays)


def test_a_file_of_another_split_is_refused_naming_both(rendered):
    path, _ = rendered
    test = cached(path.parent, split="test")  # same sample count, so only the record tells them apart
    shutil.copy(path, test.cache_path())
    with pytest.raises(CacheMismatchError) as err:
        test.load()
    message = str(err.value)
    val_key = cached(path.parent).cache_key()
    assert f"SimScenes cache {test.cache_path()} holds split 'val' with settings {val_key}" in message
    assert f"but this run needs split 'test' with settings {test.cache_key()}" in message
    assert test.cache_path().exists()  # refused, not rendered over


def test_a_file_of_other_settings_is_refused_naming_both(rendered):
    path, _ = rendered
    other = cached(path.parent, seed=1)
    shutil.copy(path, other.cache_path())
    with pytest.raises(CacheMismatchError, match=f"holds split 'val' with settings {cached(path.parent).cache_key()}"
                       f" .* needs split 'val' with settings {other.cache_key()}"):
        other.load()


CHILD = """
import logging, sys, time
from pathlib import Path

logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
from lara.data.simscenes import SimScenes
from lara.geometry import BevGrid

root = Path(sys.argv[1])
(root / f"ready-{sys.argv[2]}").touch()
while not (root / "go").exists():  # both start reading the empty cache at the same moment
    time.sleep(0.002)
ds = SimScenes(split="val", num_samples=8, image_size=(32, 64), grid=BevGrid(-10.0, 10.0, -10.0, 10.0, 1.0),
               cache_dir=root / "cache", render_processes=1, progress=False)
print("last token", ds.load()["tokens"][-1])
"""


def test_two_runs_starting_together_on_an_empty_cache_render_once(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    children = [subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path), str(i)], env=env, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT) for i in range(2)]
    deadline = time.time() + 120
    while not all((tmp_path / f"ready-{i}").exists() for i in range(2)):
        assert time.time() < deadline and all(c.poll() is None for c in children), "a child did not start"
        time.sleep(0.01)
    (tmp_path / "go").touch()
    outputs = [c.communicate(timeout=300)[0] for c in children]
    assert [c.returncode for c in children] == [0, 0], outputs
    log = "".join(outputs)
    assert log.count("SimScenes val: rendering 8 samples into") == 1, log
    assert log.count("another process is rendering this SimScenes split") == 1, log  # the other one waited
    assert outputs[0].splitlines()[-1] == outputs[1].splitlines()[-1] == "last token simscenes-val-s0-000007"
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1


def test_the_datamodule_reads_each_cache_file_once(tmp_path, monkeypatch):
    from lara.data.simscenes import SimScenesDataModule
    from lara.data.simscenes import dataset

    dm = SimScenesDataModule(grid=GRID, image_size=(32, 64), num_train=2, num_val=2, num_test=2, batch_size=1,
                             cache_dir=tmp_path, render_processes=1)
    reads = []
    real_read = dataset._read_cache_file
    monkeypatch.setattr(dataset, "_read_cache_file", lambda path: reads.append(path.name) or real_read(path))
    dm.prepare_data()  # renders, then reads each file back once to check it
    dm.setup("fit")
    dm.setup("test")
    assert sorted(reads) == sorted(p.name for p in tmp_path.glob("*.npz")) and len(reads) == 3
    assert len(dm.dataset("train")) == 2 and len(dm.dataset("test")) == 2



WORKER_UNDER_A_CAUGHT_SIGTERM = """
import multiprocessing, os, signal, time
from lara.data.simscenes.dataset import _worker_init, render_pool

# What Lightning's signal connector does before prepare_data renders: a handler that only notes SIGTERM.
signal.signal(signal.SIGTERM, lambda signum, frame: None)
ctx = multiprocessing.get_context("fork")


def sigterm_is_default(_):
    return signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


with render_pool(ctx, 2, {}) as pool:
    print("workers' SIGTERM is the default:", pool.map(sigterm_is_default, [0, 1]), flush=True)
    pool.close()
    pool.join()


def started_worker():
    _worker_init({})
    time.sleep(60)


worker = ctx.Process(target=started_worker)
worker.start()
time.sleep(0.5)
os.kill(worker.pid, signal.SIGTERM)  # what Pool.terminate() sends a worker that has not ended
worker.join(20)
print("worker exit code", worker.exitcode, flush=True)
"""


def test_a_render_worker_ends_on_sigterm_whatever_its_parent_catches(tmp_path):
    """The render pool's workers are forked after the trainer installs its SIGTERM handler: a worker
    that kept it would ignore Pool.terminate() and hang the run at the end of rendering."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.run([sys.executable, "-c", WORKER_UNDER_A_CAUGHT_SIGTERM], env=env, text=True,
                          capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines() == ["workers' SIGTERM is the default: [True, True]",
                                                f"worker exit code -{int(signal.SIGTERM)}"], proc.stdout
