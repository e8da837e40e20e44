"""SimScenes worlds and rendered samples are pinned: the same (seed, split, index) gives the same bytes.

Cached datasets and every measured table depend on what `generate_world` and the renderer
produce, so a change to either (also a change of the order of the random draws) must be
deliberate: it moves these hashes, and the new values are written here with the reason.

World floats are rounded to 1e-9 before hashing, so a last-bit difference of numpy's
arithmetic between CPUs does not move the hash while any change of a random draw does;
images, BEV labels and visibility are hashed byte for byte.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from lara.data.simscenes import SimScenes
from lara.data.simscenes.layout import SceneOptions, World, generate_world


def canonical(value) -> str:
    """A text serialisation of a world (dataclasses, arrays, numbers, strings, containers)."""
    if dataclasses.is_dataclass(value):
        fields = ", ".join(f"{f.name}={canonical(getattr(value, f.name))}" for f in dataclasses.fields(value))
        return f"{type(value).__name__}({fields})"
    if isinstance(value, np.ndarray):
        return f"array{value.shape}[{', '.join(canonical(v) for v in value.reshape(-1).tolist())}]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {canonical(value[k])}" for k in sorted(value)) + "}"
    if isinstance(value, (list, tuple)):
        return f"{type(value).__name__}[" + ", ".join(canonical(v) for v in value) + "]"
    if isinstance(value, (bool, str, type(None))):
        return repr(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{round(float(value), 9) + 0.0:.9f}"  # + 0.0: -0.0 and 0.0 serialise alike
    raise TypeError(f"canonical() cannot serialise {type(value).__name__}")


def world_hash(world: World) -> str:
    assert isinstance(world, World)
    return hashlib.sha256(canonical(world).encode()).hexdigest()


def sample_hash(details: dict) -> str:
    h = hashlib.sha256()
    for key in ("images", "vehicle", "drivable", "visibility"):
        a = np.ascontiguousarray(details[key])
        h.update(f"{key}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


# (seed, split, index) -> layout it gives, for the reader; the hash is of the whole world.
WORLDS = {
    (0, "train", 0): ("curve", "ce0511aeab2c5c2f18ff83a7b53d6e5c2b3959580e16978161e9c3863a9c7fbd"),
    (0, "train", 2): ("straight", "34aaef373bb0e52e5bf48c969ab29647c984409fbb46f535ed35dd44c752f51f"),
    (0, "train", 3): ("t_junction", "a94107c5f0d2a3e9e250df768d1d8052b79938bfe56cd74e3935497587c2c932"),  # with a car park
    (0, "train", 10): ("crossing", "5cabae3823ec34f4ddb09e42503740493181d929e09fc6e3be001dc231e29c00"),
    (0, "val", 3): ("straight", "f35410a6c00b6d7edfd53ee9074e11b53819bed607a67ed2ec948a23664a0c1a"),  # with a car park
    (3, "test", 7): ("t_junction", "9a6ee552e833a5be983897eabcdbcdea6771b4a9deee149a1a17689e101573b7"),
}


@pytest.mark.parametrize("seed, split, index", list(WORLDS))
def test_dataset_world_is_pinned(seed, split, index):
    layout, expected = WORLDS[seed, split, index]
    world = SimScenes(split=split, num_samples=index + 1, seed=seed).world(index)
    assert world.scene.description["layout"] == layout
    assert world_hash(world) == expected


# The export's worlds keep a path ahead of the ego free, and options may change the mix.
OPTION_WORLDS = {
    "path_ahead": (dict(), 42.0, "7a16e197158b04db8714031e1e1ed4a5c60e841f0df4862359126ae1681bff69"),
    "busy_crossing": (dict(layouts=("crossing",), vehicles=(30, 40), pedestrians=(20, 20), lanes_per_direction=(2, 2)),
                      0.0, "656aa9b23bdf3ed9e59e5f080732fc6266a588fe93d7270015718a0b606f805b"),
}


@pytest.mark.parametrize("name", list(OPTION_WORLDS))
def test_world_with_options_is_pinned(name):
    options, path_length, expected = OPTION_WORLDS[name]
    world = generate_world(np.random.default_rng(11), SceneOptions.from_mapping(options), path_length=path_length)
    assert world_hash(world) == expected


SAMPLES = {
    (0, "train", 0): "6af82691c1c7d4a827f02a585c9ea5b5528860c6a1c6022386fe0431c2f3eb9f",
    (0, "val", 5): "2d66dae19c9f566e3e3d49a2958f423affdc934e57339798c586f3ec4dee5101",
    (2, "test", 1): "c1792687d101280ceaf4e903b5e483306d5f25655c20e2f78578419420bf494a",
}


@pytest.mark.parametrize("seed, split, index", list(SAMPLES))
def test_rendered_sample_is_pinned(seed, split, index):
    ds = SimScenes(split=split, num_samples=index + 1, seed=seed, tasks=("vehicle", "drivable"))
    assert sample_hash(ds.render_details(index)) == SAMPLES[seed, split, index]
