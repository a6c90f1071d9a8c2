"""The oracle's disk cache: solved tables stored under a key of everything they depend on.

Files live in :func:`cache_dir` as ``<key>.npz``. Each holds its arrays, the key
again and a SHA-256 checksum of the arrays, and is written atomically (a
temporary file in the same folder, then :func:`os.replace`), so a killed
process leaves either the old file or the new one, never half of one. A file
that cannot be read, holds another key or fails its checksum is reported with a
:class:`RuntimeWarning` naming it, and the caller recomputes (and overwrites it).

The folder is bounded: after every :func:`store`, the least recently used
files (by modification time, which :func:`load` refreshes) are deleted until
the cache's files take at most ``$DOGSHEEP_CACHE_MAX_MB`` (default 2000 MB,
10⁶ bytes each); the file just written is never deleted, and only the cache's
own ``<64 hex digits>.npz`` files are counted or deleted.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from ..errors import ConfigError

ENV_VAR = "DOGSHEEP_CACHE_DIR"
DEFAULT_DIR = Path("~/.cache/dogsheep_marl/oracle")
MAX_MB_ENV = "DOGSHEEP_CACHE_MAX_MB"
DEFAULT_MAX_MB = 2000.0
MB = 10**6
_NAME = re.compile(r"[0-9a-f]{64}\.npz")  # the cache's own files: make_key's digest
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
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except FileNotFoundError:  # evicted by another process since exists()
            return None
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
    try:
        os.utime(path)  # used now: the last to be evicted
    except OSError:  # a read-only cache still serves
        pass
    return arrays


def limit(value, env: str, default: float, scale: float, name: str) -> float:
    """A limit: ``value`` if given (in bytes or seconds), else ``$env`` (in units
    of ``scale``: MB or seconds; ``inf`` for none), else ``default`` (in those
    units). A bad value is refused, naming where it came from."""
    if value is None:
        text = os.environ.get(env, "").strip()
        if not text:
            return default * scale
        try:
            value = float(text)
        except ValueError:
            value = -1.0
        if not value >= 0:  # also NaN
            raise ConfigError(f"invalid {env}={text!r}: must be a number >= 0 (or inf for no limit)")
        return value * scale
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
        raise ValueError(f"invalid {name}={value!r}: must be a number >= 0 (or math.inf for no limit)")
    return float(value)


def size_cap(value: float | None = None) -> float:
    """The cache's cap in bytes: ``value`` if given, else ``$DOGSHEEP_CACHE_MAX_MB``
    (MB of 10⁶ bytes; ``inf`` for none), else 2000 MB."""
    return limit(value, MAX_MB_ENV, DEFAULT_MAX_MB, MB, "max_bytes")


def evict(directory: Path | None = None, cap: float | None = None, keep: Path | None = None) -> list[Path]:
    """Delete the least recently used cache files until they take at most
    ``cap`` bytes (:func:`size_cap` if ``None``), never ``keep``; returns the
    deleted paths. Files that vanish meanwhile (another process) are skipped."""
    cap = size_cap(cap)
    folder = directory or cache_dir()
    files = []
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return []
    for entry in entries:
        if _NAME.fullmatch(entry.name):
            try:
                if not entry.is_file(follow_symlinks=False):
                    continue
                info = entry.stat()
            except OSError:  # vanished meanwhile
                continue
            files.append((info.st_mtime_ns, entry.name, info.st_size, Path(entry.path)))
    total = sum(size for _, _, size, _ in files)
    keep = Path(keep).resolve() if keep is not None else None
    removed = []
    for _, _, size, path in sorted(files):  # oldest first
        if total <= cap:
            break
        if keep is not None and path.resolve() == keep:
            continue
        try:
            path.unlink()
        except FileNotFoundError:  # another process evicted it first
            pass
        except OSError:  # cannot be deleted (permissions): it stays, and counts
            continue
        total -= size
        removed.append(path)
    return removed


def store(key: str, arrays: dict, directory: Path | None = None, max_bytes: float | None = None) -> Path:
    """Write ``arrays`` under ``key`` atomically, then :func:`evict` the least
    recently used other files down to ``max_bytes`` (bytes; ``None``:
    ``$DOGSHEEP_CACHE_MAX_MB``, else 2000 MB); returns the file's path."""
    cap = size_cap(max_bytes)  # checked before anything is written
    path = path_for(key, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = dict(arrays)
    payload[_KEY] = np.array(key)
    payload[_CHECKSUM] = np.array(_checksum(arrays))
    atomic_write(path, lambda handle: np.savez(handle, **payload))
    evict(path.parent, cap, keep=path)
    return path
