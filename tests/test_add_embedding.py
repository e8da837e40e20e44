"""The README's "Add an input embedding" and "Add a query embedding" steps, followed literally.

The Python and YAML blocks of each section are read from README.md and written where the
README says (the Python module on sys.path, as PYTHONPATH=$PWD does; the YAML file into a copy
of conf/); the override of its `python src/train.py` line is composed, and the built model runs
one forward pass. A wrong step in the README makes this test fail.
"""

from __future__ import annotations

import re
import shutil
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from helpers import CONF, REPO
from lara.geometry import BevGrid
from lara.training.build import build_model

SECTIONS = {"input_emb": "## Add an input embedding", "query": "## Add a query embedding"}


def readme_steps(heading: str) -> dict:
    """The section's code blocks: {'python': (file, code), 'yaml': (path, text), 'override': 'k=v'}."""
    text = (REPO / "README.md").read_text()
    assert heading in text, f"README.md has no section {heading!r}"
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    blocks = {"python": [], "yaml": [], "bash": []}
    for lang, body in re.findall(r"```(python|yaml|bash)\n(.*?)```", section, flags=re.S):
        blocks[lang].append(body)
    assert len(blocks["python"]) == len(blocks["yaml"]) == 1 and blocks["bash"], \
        f"{heading}: expected a python, a yaml and one or more bash blocks, got {blocks}"
    python, yaml = blocks["python"][0], blocks["yaml"][0]
    py_file = re.match(r"# (\S+\.py)", python).group(1)
    yaml_path = re.match(r"# (conf/\S+\.yaml)", yaml).group(1)
    # each bash block: the overrides of its `python src/train.py ...` line
    overrides = [re.search(r"python src/train\.py ((?:\S+=\S+\s*)+)$", b.strip()).group(1).split() for b in blocks["bash"]]
    return {"python": (py_file, python), "yaml": (yaml_path, yaml), "override": overrides[0][0],
            "more": overrides[1:]}


def nuscenes_like_rig(batch: int, cameras: int, image_size) -> tuple[torch.Tensor, torch.Tensor]:
    """Cameras looking out horizontally around the car: intrinsics [B, C, 3, 3], cam_to_ego [B, C, 4, 4]."""
    h, w = image_size
    k = torch.tensor([[w / 2.0, 0.0, w / 2.0], [0.0, w / 2.0, h / 2.0], [0.0, 0.0, 1.0]])
    cam_to_ego = []
    for c in range(cameras):
        yaw = 2 * torch.pi * c / cameras
        forward = torch.tensor([torch.cos(torch.tensor(yaw)), torch.sin(torch.tensor(yaw)), 0.0])
        right = torch.tensor([forward[1], -forward[0], 0.0])
        down = torch.tensor([0.0, 0.0, -1.0])
        pose = torch.eye(4)
        pose[:3, :3] = torch.stack([right, down, forward], dim=1)  # camera x right, y down, z forward
        pose[:3, 3] = torch.tensor([1.0, 0.0, 1.5])
        cam_to_ego.append(pose)
    return k.expand(batch, cameras, 3, 3).clone(), torch.stack(cam_to_ego).expand(batch, cameras, 4, 4).clone()


@pytest.mark.parametrize("group", sorted(SECTIONS))
def test_readme_embedding_steps_build_and_run(group, tmp_path, monkeypatch):
    steps = readme_steps(SECTIONS[group])
    py_file, code = steps["python"]
    yaml_path, yaml_text = steps["yaml"]
    assert yaml_path.startswith(f"conf/{group}/"), f"the README puts the config in {yaml_path}, not conf/{group}/"

    root = tmp_path / "repo"  # stands for the repository root the README speaks of
    shutil.copytree(CONF, root / "conf", ignore=shutil.ignore_patterns("sweep"))
    (root / py_file).write_text(code)
    (root / yaml_path).write_text(yaml_text)
    module_name = py_file.removesuffix(".py")
    monkeypatch.syspath_prepend(str(root))  # PYTHONPATH=$PWD
    monkeypatch.delitem(sys.modules, module_name, raising=False)

    key, choice = steps["override"].split("=", 1)
    assert key == group
    with initialize_config_dir(config_dir=str(root / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[steps["override"], "experiment=tiny"])
    assert OmegaConf.select(cfg, f"{group}._target_").startswith(f"{module_name}.")

    cameras, image_size = 6, tuple(cfg.data.image_size)
    model = build_model(cfg, num_cameras=cameras, grid=BevGrid(**cfg.grid), num_outputs=1, image_size=image_size)
    embedding = model.input_embedding if group == "input_emb" else model.query_embedding
    assert type(embedding).__module__ == module_name, "the model does not hold the README's class"

    intrinsics, cam_to_ego = nuscenes_like_rig(2, cameras, image_size)
    images = torch.randn(2, cameras, 3, *image_size)
    logits = model(images, intrinsics, cam_to_ego)
    assert logits.shape == (2, 1, *BevGrid(**cfg.grid).shape)
    assert torch.isfinite(logits).all()

    if group == "input_emb":  # the README's second command: the new embedding as a composite's part
        assert len(steps["more"]) == 1, "the README shows how to add the embedding to a composite"
        with initialize_config_dir(config_dir=str(root / "conf"), version_base="1.3"):
            cfg = compose(config_name="train", overrides=[*steps["more"][0], "experiment=tiny"])
        model = build_model(cfg, num_cameras=cameras, grid=BevGrid(**cfg.grid), num_outputs=1, image_size=image_size)
        composite = model.input_embedding
        assert type(composite.parts[-1]).__module__ == module_name and composite.names[-1] == choice
        assert composite.out_dim == sum(p.out_dim for p in composite.parts) and len(composite.parts) > 1
        assert torch.isfinite(model(images, intrinsics, cam_to_ego)).all()
