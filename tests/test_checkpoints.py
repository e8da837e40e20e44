"""Opening a checkpoint never runs code: weights_only=True everywhere, and the project's own files pass it."""

import pytest
import torch

from lara.training.checkpoints import load_checkpoint
from helpers import run_cli


class CreatesAFile:
    """Unpickling this opens (creates) a file: the stand-in for any code a crafted checkpoint runs."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return open, (str(self.path), "w")


@pytest.fixture
def crafted(tmp_path):
    marker = tmp_path / "code-ran"
    path = tmp_path / "crafted.ckpt"
    torch.save({"state_dict": {}, "lara_config": {"x": CreatesAFile(marker)}}, path)
    assert not marker.exists()
    return path, marker


def test_a_checkpoint_whose_pickle_runs_code_is_refused(crafted):
    path, marker = crafted
    with pytest.raises(ValueError, match=r"crafted\.ckpt holds a Python object \(io\.open\).*refused"):
        load_checkpoint(path)
    assert not marker.exists()


@pytest.mark.parametrize("script", ["eval.py", "train.py"])
def test_eval_and_resume_refuse_it_before_anything_runs(crafted, tmp_path, script):
    path, marker = crafted
    args = [f"ckpt_path={path}"] + (["experiment=tiny", "logger=none", "hydra.run.dir=r"] if script == "train.py" else [])
    p = run_cli(args, tmp_path, script=script, check=False)
    assert p.returncode != 0 and "crafted.ckpt holds a Python object (io.open)" in p.stderr
    assert not marker.exists()
