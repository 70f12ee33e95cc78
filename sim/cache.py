"""A per-user cache of arrays that are slow to compute and follow from code and inputs alone.

An entry is named by a key: the SHA-256 of everything it was computed from (the inputs'
bytes and the source files of the modules that compute it), so editing that code, a
description or a library version makes a new entry rather than reading a stale one. The
directory is ``$HIL_DODGE_CACHE``, else ``$XDG_CACHE_HOME/hil-dodge``, else
``~/.cache/hil-dodge``; deleting it only costs the time to compute again. An entry that
cannot be read or has the wrong shape is computed again; one that cannot be written (a
read-only home) is not kept.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from types import ModuleType

import numpy as np


def cache_dir() -> Path:
    """Return the cache's directory (not created)."""
    if os.environ.get("HIL_DODGE_CACHE"):
        return Path(os.environ["HIL_DODGE_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "hil-dodge"


def cache_key(*inputs: bytes | str, modules: tuple[ModuleType, ...] = ()) -> str:
    """Return the hex SHA-256 of ``inputs`` and of the source files of ``modules``."""
    digest = hashlib.sha256()
    for part in (*inputs, *(Path(str(m.__file__)).read_bytes() for m in modules)):
        data = part.encode() if isinstance(part, str) else part
        digest.update(len(data).to_bytes(8, "little"))
        digest.update(data)
    return digest.hexdigest()


def entry_path(name: str, key: str) -> Path:
    """Return where entry ``name`` with ``key`` lives."""
    return cache_dir() / f"{name}-{key[:32]}.npy"


def load(name: str, key: str, shape: tuple[int, ...]) -> np.ndarray | None:
    """Return the cached float array ``name`` for ``key`` if it is there and has ``shape``."""
    try:
        array = np.load(entry_path(name, key), allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if array.shape != shape or array.dtype.kind != "f":
        return None
    return np.asarray(array)


def store(name: str, key: str, array: np.ndarray) -> None:
    """Keep ``array`` as entry ``name`` for ``key`` (written whole, then renamed into place,
    so a reader never sees half an entry); skipped where the cache cannot be written."""
    path = entry_path(name, key)
    temporary = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp", delete=False) as f:
            temporary = Path(f.name)
            np.save(f, array, allow_pickle=False)
        os.replace(temporary, path)
    except OSError:
        if temporary is not None:
            temporary.unlink(missing_ok=True)
