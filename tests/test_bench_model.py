"""benchmarks/bench_model.py for every model: the paper line is that model's paper experiment (its
parameter count, pinned exactly in tests/test_baselines.py), the CPU line its CPU twin, each step
line a time and a peak memory (nothing asserted on the times)."""

import importlib.util
import re

import pytest

from helpers.config import CONF

SCRIPT = CONF.parent / "benchmarks" / "bench_model.py"

# Millions of parameters of each model's paper experiment, as printed (3 decimals).
PAPER_MILLIONS = {"lara": "11.758", "lift_splat": "12.599", "cvt": "1.080", "simple_bev": "41.591"}


def _bench():
    spec = importlib.util.spec_from_file_location("bench_model", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("model", sorted(PAPER_MILLIONS))
def test_each_model_gets_its_paper_experiment_and_its_cpu_twin(model, capsys):
    bench = _bench()
    bench.main(["--model", model, "--skip-paper-step", "--repeats", "1"])
    out = capsys.readouterr().out
    paper = re.search(rf"^\[paper {bench.PAPER_EXPERIMENTS[model]}\].* parameters: ([\d.]+) M", out, flags=re.M)
    assert paper and paper.group(1) == PAPER_MILLIONS[model], out
    step = re.search(r"^\[cpu-default\] train step, batch 4 x 6 x \(56, 120\), grid \(100, 100\).*: ([\d.]+) s .*"
                     r"peak RSS ([\d.]+) GiB", out, flags=re.M)
    assert step and float(step.group(1)) > 0 and float(step.group(2)) > 0, out
