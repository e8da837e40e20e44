"""Files written whole or not at all: a crash never leaves a half-written record or cache file; and
a file named by its content (file_sha256), for the records that say which file a run read."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path


def atomic_write(path: Path, write) -> None:
    """Write through `write(fh)` (a binary file) into a temporary file, fsync, then rename onto `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_json(path: Path, obj, indent: int | None = 2, **dumps_kwargs) -> None:
    """Atomic JSON write; values json cannot hold (paths, numpy scalars) are written as str."""
    dumps_kwargs.setdefault("default", str)
    text = json.dumps(obj, indent=indent, **dumps_kwargs)
    atomic_write(Path(path), lambda fh: fh.write(text.encode()))


def read_json(path: Path):
    """The parsed file, or None when it is missing or not valid JSON."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def file_sha256(path: Path) -> str:
    """The hex sha256 of the file's bytes, read in 1 MiB blocks (a paper encoder's file is ~70 MB)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
