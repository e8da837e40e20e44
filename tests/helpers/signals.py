"""A Lightning callback that sends its own process a real SIGTERM at a chosen point of a run, once.

Given on the command line (`+callbacks.extra.sig._target_=helpers.signals.SigtermDuring ...`, with
tests/ on PYTHONPATH), so the signal arrives through the OS exactly where a cluster's would:
in the middle of a validation or a test. `marker` is a file it creates when it fires; while the
file exists it does nothing, so the continued run (which must have the same config) goes on.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import lightning as L


class SigtermDuring(L.Callback):
    def __init__(self, stage: str, marker: str, min_step: int = 0):
        assert stage in ("validate", "test"), stage
        self.stage, self.marker, self.min_step = stage, Path(marker), min_step

    def _fire(self, trainer) -> None:
        if self.marker.exists() or trainer.global_step < self.min_step:
            return
        self.marker.write_text(str(trainer.global_step))
        os.kill(os.getpid(), signal.SIGTERM)

    def on_validation_batch_end(self, trainer, *args, **kwargs) -> None:
        if self.stage == "validate" and not trainer.sanity_checking:
            self._fire(trainer)

    def on_test_batch_end(self, trainer, *args, **kwargs) -> None:
        if self.stage == "test":
            self._fire(trainer)
