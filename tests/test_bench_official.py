"""benchmarks/bench_official.py without the official repository: what it asks for when a piece is
missing. (The comparison itself needs a checkout of valeoai/LaRa and three packages this project
does not install; its numbers are in docs/performance.md.)"""

from __future__ import annotations

import importlib.util
import sys

import pytest

from helpers.config import CONF

SCRIPT = CONF.parent / "benchmarks" / "bench_official.py"


@pytest.fixture
def bench(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPT.parent))  # it imports bench_gpu beside it
    spec = importlib.util.spec_from_file_location("bench_official", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_directory_that_is_not_the_official_repository_is_named(bench, tmp_path):
    with pytest.raises(SystemExit, match=r"--official .*: not a checkout of valeoai/LaRa \(no configs/model/LaRa.yaml\)"):
        bench.official_model(tmp_path)


def test_a_missing_package_of_the_official_model_says_how_to_install_it(bench, tmp_path, monkeypatch):
    (tmp_path / "configs" / "model").mkdir(parents=True)
    (tmp_path / "configs" / "model" / "LaRa.yaml").write_text("net: {}\n")
    monkeypatch.setitem(sys.modules, "efficientnet_pytorch", None)  # an import of it raises ImportError
    with pytest.raises(SystemExit, match=r"needs efficientnet_pytorch: pip install --no-deps --target DIR "
                                         r"efficientnet_pytorch==0.7.1 einops fairscale"):
        bench.official_model(tmp_path)
    assert str(tmp_path) not in sys.path  # nothing of the official checkout left on the path
