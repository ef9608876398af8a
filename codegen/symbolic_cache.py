"""Results of the sympy derivation kept on disk, so that generating a design seen before does
not import sympy (about half a second of a cold generation).

Entries are exact: floats are stored as ``float.hex`` and read back bit for bit, so a cached
run renders the same bytes as one that derives.  :func:`put` merges into the file under an
exclusive ``flock`` of ``<file>.lock`` beside it (read, merge, atomic replace), so that
concurrent processes (pytest-xdist workers) never drop each other's entries.  The file name carries a hash of the
derivation's source (``design.py``) and the sympy version, so a change to either starts a new
file.  Only speed depends on it: an unreadable or unwritable cache is a miss, never an error.
The directory is :func:`jinja_cache.cache_root` (``$CLIMBGEN_CACHE_DIR``, else ``~/.cache/climbgen``).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

from .atomic import replace_file
from .jinja_cache import cache_root

_DERIVATION_SOURCE = Path(__file__).with_name("design.py")


def number_key(*values: object) -> str | None:
    """A key for exact int/float inputs (type and bits), or None for anything else."""
    parts = []
    for v in values:
        if type(v) is int:
            parts.append(f"i{v}")
        elif type(v) is float:
            parts.append(v.hex())
        else:
            return None
    return " ".join(parts)


@lru_cache(maxsize=1)
def _path() -> Path | None:
    root = cache_root()
    try:
        version = metadata.version("sympy")
        source = _DERIVATION_SOURCE.read_bytes()
    except (OSError, metadata.PackageNotFoundError):
        return None
    digest = hashlib.sha256(version.encode() + b"\0" + source).hexdigest()[:16]
    return root / f"symbolic-{digest}.json"


def _load() -> dict[str, dict[str, Any]]:
    path = _path()
    try:
        data = json.loads(path.read_text(encoding="utf-8")) if path else {}
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


@lru_cache(maxsize=1)
def _entries() -> dict[str, dict[str, Any]]:
    """The cache as read once per process (and updated in memory by :func:`put`)."""
    return _load()


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"hex"}:
            return float.fromhex(value["hex"])
        return {k: _decode(v) for k, v in value.items()}
    return value


def _encode(value: Any) -> Any:
    if isinstance(value, float):
        return {"hex": value.hex()}
    if isinstance(value, dict):
        return {k: _encode(v) for k, v in value.items()}
    return value


def get(kind: str, key: str) -> Any | None:
    """The stored value, or None on a miss."""
    value = _entries().get(kind, {}).get(key)
    return None if value is None else _decode(value)


def put(kind: str, key: str, value: Any) -> None:
    """Store ``value`` (nested dicts of str, float); merged with the file under its lock and
    written atomically."""
    _entries().setdefault(kind, {})[key] = _encode(value)
    path = _path()
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path.with_name(path.name + ".lock"), "a", encoding="utf-8") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)   # released when the file closes
            merged = _load()
            for k, entries in _entries().items():
                merged.setdefault(k, {}).update(entries)
            replace_file(path, json.dumps(merged, sort_keys=True))
    except OSError:
        pass
