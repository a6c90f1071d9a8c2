"""The oracle's disk cache: solved tables stored under a key of everything they depend on.

Files live in :func:`cache_dir` as ``<key>.npz``. Each holds its arrays, the key
again and a SHA-256 checksum of the arrays, and is written atomically (a
temporary file in the same folder, then :func:`os.replace`), so a killed
process leaves either the old file or the new one, never half of one. A file
that cannot be read, holds another key or fails its checksum is reported with a
:class:`RuntimeWarning` naming it, and the caller recomputes (and overwrites it).
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path

import numpy as np

from ..atomic import atomic_write

ENV_VAR = "DOGSHEEP_CACHE_DIR"
DEFAULT_DIR = Path("~/.cache/dogsheep_marl/oracle")
_KEY = "__key__"
_CHECKSUM = "__checksum__"


def cache_dir() -> Path:
    """The cache folder: ``$DOGSHEEP_CACHE_DIR`` if set, else ``~/.cache/dogsheep_marl/oracle``."""
    return Path(os.environ.get(ENV_VAR) or DEFAULT_DIR).expanduser()


def make_key(fields: dict) -> str:
    """A hex SHA-256 of a JSON-serialisable description of what a table depends on."""
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


def _checksum(arrays: dict) -> str:
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def path_for(key: str, directory: Path | None = None) -> Path:
    return (directory or cache_dir()) / f"{key}.npz"


def load(key: str, directory: Path | None = None, shapes: dict | None = None) -> dict | None:
    """The arrays stored under ``key``, or ``None`` if there are none or the
    file is corrupt (then with a warning naming the file). ``shapes``, if
    given, names the arrays expected and their shapes."""
    path = path_for(key, directory)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
        stored_key = str(arrays.pop(_KEY))
        stored_sum = str(arrays.pop(_CHECKSUM))
        if stored_key != key:
            raise ValueError("it holds another key")
        if stored_sum != _checksum(arrays):
            raise ValueError("its checksum does not match its contents")
        if shapes is not None and {name: a.shape for name, a in arrays.items()} != shapes:
            raise ValueError(f"it holds {sorted(arrays)} of other shapes than {shapes}")
    except Exception as err:  # any unreadable file is treated alike: report and recompute
        warnings.warn(f"oracle cache file {path} is corrupt ({err}); recomputing it", RuntimeWarning, stacklevel=3)
        return None
    return arrays


def store(key: str, arrays: dict, directory: Path | None = None) -> Path:
    """Write ``arrays`` under ``key`` atomically; returns the file's path."""
    path = path_for(key, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = dict(arrays)
    payload[_KEY] = np.array(key)
    payload[_CHECKSUM] = np.array(_checksum(arrays))
    atomic_write(path, lambda handle: np.savez(handle, **payload))
    return path
