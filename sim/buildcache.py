"""Firmware build cache: every distinct generated tree is built once, then loaded from the cache.

``climbgen sim`` and ``climbgen robust`` (and every worker of a campaign) ask :func:`host_library`
for the host port's shared library of a design.  The key is the SHA-256 of the rendered files
(every path and text: the design data and the templates that render it) and of the host
compiler's identity (``HOST_CC``, default ``gcc``, and the first line of its ``--version``), so
a changed design, template or compiler builds anew and nothing stale is ever loaded.

Location (documented in docs/robust.md): ``$CLIMBGEN_CACHE_DIR`` if set, else
``$XDG_CACHE_HOME/climbgen`` (``~/.cache/climbgen``).  An entry is ``<dir>/<key>/`` holding
``firmware/`` (the generated tree) and ``build/host/libclimbgen.so``; delete the directory to
empty the cache.  Safe with concurrent runs: a build happens under an exclusive ``flock`` of
``<dir>/<key>.lock`` in a private temporary directory that is renamed into place in one step, so
a process sees either no entry or a complete one, and two processes never build the same key.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from codegen import output

from .harness import BuildError

LIB = Path("build") / "host" / "libclimbgen.so"


def default_dir() -> Path:
    """The cache directory: $CLIMBGEN_CACHE_DIR, else $XDG_CACHE_HOME/climbgen."""
    env = os.environ.get("CLIMBGEN_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "climbgen"


@functools.lru_cache(maxsize=None)
def _compiler_id(cc: str) -> str:
    try:
        r = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    except OSError as exc:
        raise BuildError(f"host compiler {cc!r} cannot be run: {exc}") from None
    return f"{cc}\n{(r.stdout.splitlines() or [''])[0]}"


def key(files: dict[str, str]) -> str:
    """Cache key of a rendered tree (hex SHA-256, 16 digits) for the current host compiler."""
    h = hashlib.sha256(_compiler_id(os.environ.get("HOST_CC", "gcc")).encode())
    for path in sorted(files):
        h.update(b"\0" + path.encode() + b"\0" + files[path].encode())
    return h.hexdigest()[:16]


def _build(files: dict[str, str], tmp: Path) -> None:
    output.write_tree(tmp / "firmware", files, force=True)
    # BUILD relative to the tree: the Makefile then never sees the (maybe spaced) cache path;
    # the library only, not the host example
    r = subprocess.run(["make", "-s", "-C", str(tmp / "firmware"), "../build/host/libclimbgen.so",
                        "BUILD=../build"], capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"make host failed for the generated firmware:\n{r.stdout}{r.stderr}")


def host_library(files: dict[str, str], cache_dir: Path | None = None) -> Path:
    """The built ``libclimbgen.so`` of the rendered tree ``files`` (built now if not cached)."""
    root = default_dir() if cache_dir is None else cache_dir
    k = key(files)
    entry = root / k
    lib = entry / LIB
    if lib.exists():
        return lib
    try:
        root.mkdir(parents=True, exist_ok=True)
        with open(root / f"{k}.lock", "w", encoding="utf-8") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if lib.exists():                   # another process built it while we waited
                return lib
            tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{k}-", dir=root))
            try:
                _build(files, tmp)
                if entry.exists():             # a stale, incomplete entry (no library)
                    shutil.rmtree(entry)
                tmp.rename(entry)
            finally:
                if tmp.exists():
                    shutil.rmtree(tmp, ignore_errors=True)
    except OSError as exc:
        raise output.OutputError(f"build cache {root}: {exc.strerror or exc}") from None
    return lib
