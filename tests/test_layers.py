"""The readers of records load no torch: a report or a dashboard starts in the time Python takes.

Training writes metrics.json (lara.records, which imports neither torch nor Lightning); what reads
and draws the records (src/report.py, src/dashboard.py and the analysis modules behind them)
must not pull in the model code.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from helpers import REPO

HEAVY = ("torch", "lightning", "torchmetrics", "timm", "cv2")


@pytest.mark.parametrize("code", [
    "import lara.records",
    "import lara.analysis.report, lara.analysis.findings, lara.analysis.runs, lara.analysis.curves",
    "import lara.analysis.dashboard",
    "import lara.config_checks, lara.group_choices, lara.wandb_sweeps",  # train.py checks before torch loads
    f"import runpy, sys; sys.argv = ['report.py', '--help']; runpy.run_path({str(REPO / 'src' / 'report.py')!r}, run_name='__main__')",
    f"import runpy, sys; sys.argv = ['dashboard.py', '--help']; runpy.run_path({str(REPO / 'src' / 'dashboard.py')!r}, run_name='__main__')",
], ids=["records", "analysis", "dashboard", "config checks", "report.py", "dashboard.py"])
def test_reading_records_loads_no_torch(code):
    probe = (f"import sys, atexit\n"
             f"atexit.register(lambda: print('LOADED', sorted(m for m in {HEAVY!r} if m in sys.modules)))\n{code}")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(REPO / "src"), "PATH": "/usr/bin:/bin"})
    assert "LOADED []" in out.stdout, (out.stdout[-2000:], out.stderr[-2000:])
