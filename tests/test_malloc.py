"""lara.training.malloc: training's `malloc` setting (glibc's malloc keeps freed memory)."""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from lara.training import malloc

LINUX = sys.platform.startswith("linux")

# In a fresh process (the setting is process-wide): the minor page faults of touching a freed 64 MiB
# block's size again, after a few rounds in which the heap settles.
REFAULTS = """
import resource, sys, torch
from lara.training.malloc import apply_malloc
print(apply_malloc(sys.argv[1]))
faults = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(6):
    torch.ones(16, 2**20).sum()
start = faults()
torch.ones(16, 2**20).sum()
print(faults() - start)
"""


def _refaults(choice: str) -> tuple[str, int]:
    done = subprocess.run([sys.executable, "-c", REFAULTS, choice], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    applied, faults = done.stdout.split()[-2:]
    return applied, int(faults)


@pytest.mark.skipif(not LINUX, reason="malloc=keep is glibc's mallopt: Linux only")
def test_keep_reuses_a_freed_block_without_page_faults_where_the_system_malloc_faults_it_in_again():
    pages = 64 * 2**20 // 4096
    assert _refaults("system") == ("system", pytest.approx(pages, rel=0.1))  # given back, touched anew
    applied, faults = _refaults("keep")
    assert applied == "keep" and faults < pages // 20
    assert _refaults("auto")[0] == "keep"


# Six train steps of a small conv net on 64 MiB maps (blocks the system malloc gives back) in a
# fresh process: a hash of the weights, and the fewest minor page faults of the last three steps
# (the heap can take a few steps to settle under keep: one run in several faulted 33 k at step 3).
STEPS = """
import hashlib, resource, sys, torch
from lara.training.malloc import apply_malloc
apply_malloc(sys.argv[1])
torch.manual_seed(0)
net = torch.nn.Sequential(torch.nn.Conv2d(64, 64, 3, padding=1), torch.nn.BatchNorm2d(64), torch.nn.ReLU(),
                          torch.nn.Conv2d(64, 1, 1))
opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
x = torch.randn(4, 64, 256, 256)
faults = []
for _ in range(6):
    start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    opt.zero_grad()
    net(x).square().mean().backward()
    opt.step()
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start)
weights = torch.cat([p.detach().flatten() for p in net.parameters()]).numpy().tobytes()
print(hashlib.sha256(weights).hexdigest(), min(faults[3:]))
"""


@pytest.mark.skipif(not LINUX, reason="malloc=keep is glibc's mallopt: Linux only")
def test_where_freed_blocks_go_changes_no_value():
    """`malloc` is a result-neutral key (records.RESULT_NEUTRAL_KEYS): the same weights bit for bit."""
    runs = {}
    for choice in ("system", "keep"):
        done = subprocess.run([sys.executable, "-c", STEPS, choice], capture_output=True, text=True, timeout=300,
                              env={**os.environ, "OMP_NUM_THREADS": "2"})
        assert done.returncode == 0, done.stderr
        digest, faults = done.stdout.split()[-2:]
        runs[choice] = digest, int(faults)
    assert runs["system"][1] > 10 * max(runs["keep"][1], 100)  # the two processes did allocate differently
    assert runs["system"][0] == runs["keep"][0]


@pytest.fixture
def no_glibc(monkeypatch):
    def no_libc(name):
        raise OSError(f"{name}: cannot open shared object file")
    monkeypatch.setattr(malloc.ctypes, "CDLL", no_libc)


def test_keep_without_glibc_is_refused_with_the_choices_that_run(no_glibc):
    with pytest.raises(ValueError, match=r"malloc=keep: this system has no glibc mallopt \(libc.so.6: cannot open.*\); "
                                         r"malloc=auto or malloc=system runs with this system's allocator"):
        malloc.apply_malloc("keep")


def test_auto_without_glibc_leaves_the_allocator_and_says_so(no_glibc, caplog):
    with caplog.at_level(logging.INFO, logger=malloc.__name__):
        assert malloc.apply_malloc("auto") == "system"
    assert "malloc=auto: this system has no glibc mallopt" in caplog.text


def test_system_changes_nothing(no_glibc, monkeypatch):
    monkeypatch.setattr(malloc, "_kept", False)  # as in a fresh process (this one may have trained with keep)
    assert malloc.apply_malloc("system") == "system"  # mallopt is not even looked up


def test_an_unknown_choice_is_refused():
    with pytest.raises(ValueError, match=r"malloc='jemalloc': must be one of auto, keep, system"):
        malloc.apply_malloc("jemalloc")


@pytest.mark.skipif(not LINUX, reason="benchmarks/bench_malloc.py compares glibc's malloc settings: Linux only")
@pytest.mark.parametrize("what", ["train step", "evaluation forward"])
def test_the_malloc_benchmark_runs_each_side_in_its_own_process_and_prints_the_paired_ratio(what):
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_malloc.py"
    done = subprocess.run([sys.executable, str(script), "--experiment", "tiny", "--threads", "1", "--rounds", "2",
                           "--steps", "1", *(["--eval"] if what == "evaluation forward" else [])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert re.search(rf"^torch .*, {what}; 2 rounds of 1 timed steps a process$", out, flags=re.M), out
    # rounds alternate the order: system, keep / keep, system
    assert re.findall(r"^round (\d) (system|keep):", out, flags=re.M) == [("1", "system"), ("1", "keep"),
                                                                        ("2", "keep"), ("2", "system")]
    for side in ("system", "keep"):
        assert re.search(rf"^\| {side} \| [\d.]+ s \| [\d,]+ \| [\d.]+ \| [\d.]+ \|$", out, flags=re.M), side
    assert re.search(r"^keep / system by round: [\d.]+, [\d.]+; median [\d.]+, keep faster in \d of 2$", out, flags=re.M)


def test_system_after_keep_in_one_process_is_recorded_as_keep(monkeypatch, caplog):
    """A reused sweep worker cannot go back to glibc's defaults: what it returns stays true."""
    monkeypatch.setattr(malloc, "_kept", True)
    with caplog.at_level(logging.WARNING, logger=malloc.__name__):
        assert malloc.apply_malloc("system") == "keep"
    assert "this process already keeps freed memory" in caplog.text
