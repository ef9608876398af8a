"""Firmware build cache: every distinct host library is built once, then loaded from the cache.

``climbgen sim``, ``tune``, ``experiment`` and ``robust`` (and every worker of a campaign) ask
:func:`host_library` for the host port's shared library of a design.  Its key is the SHA-256 of
the files that build it (:func:`is_host_file`: the Makefile, which holds the compiler flags, the
top-level C sources and headers and ``ports/host/``, every path and text) and of the host
compiler's identity (``HOST_CC``, default ``gcc``, and the first line of its ``--version``), so
a changed design, template, flag or compiler builds anew and nothing stale is ever loaded.
Only the shared library is built (``make ../build/host/libclimbgen.so``), not the example.

A second, cheaper key skips the derivation itself (:func:`design_library`): the hash of the
robot description (every value of the ``RobotSpec``, feedforward included), of the generator
(every ``.py`` of the codegen package and every template) and of the versions of Python, numpy,
scipy, sympy, mpmath and jinja2, plus the compiler's identity.  ``design-<hash>`` records which
library that design built; a design seen before is then loaded without being derived or rendered.
Any change to the generator's code or templates changes that hash, so it can only miss.

Location (docs/robust.md, README "Caches"): ``$CLIMBGEN_CACHE_DIR`` if set, else
``$XDG_CACHE_HOME/climbgen`` (``~/.cache/climbgen``); the compiled templates and derivation
results live there too.  An entry is ``<dir>/<key>/`` holding ``firmware/`` (the host files)
and ``build/host/libclimbgen.so``; delete the directory to empty the cache.  Safe with
concurrent runs and with spaces in the path: a build happens under an exclusive ``flock`` of
``<dir>/<key>.lock`` in a private temporary directory that is renamed into place in one step
(make only ever sees paths relative to the tree), so a process sees either no entry or a
complete one and two processes never build the same key; ``design-<hash>`` files are replaced
atomically.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import Callable

from climbgen import codegen
from climbgen.codegen import output, render
from climbgen.codegen.atomic import replace_file
from climbgen.codegen.config import RobotSpec
from climbgen.codegen.jinja_cache import cache_root

from .harness import BuildError

LIB = Path("build") / "host" / "libclimbgen.so"
#: Installed packages whose numerics the generated numbers depend on (for :func:`design_key`).
_GENERATOR_LIBRARIES = ("numpy", "scipy", "sympy", "mpmath", "jinja2")


def default_dir() -> Path:
    """The cache directory: $CLIMBGEN_CACHE_DIR, else $XDG_CACHE_HOME/climbgen."""
    return cache_root()


def is_host_file(path: str) -> bool:
    """Is ``path`` (relative, in a rendered tree) one the host library is built from: the
    Makefile, a top-level C source or header, or under ``ports/host/``?"""
    return (path == "Makefile" or path.startswith("ports/host/")
            or ("/" not in path and path.endswith((".c", ".h"))))


def tree_files(tree: Path) -> dict[str, str]:
    """The files of the generated tree on disk at ``tree`` that :func:`is_host_file` accepts
    (relative POSIX path -> text): what :func:`host_library` needs to build that tree's
    library, edits included."""
    files = {}
    for path in sorted(p for p in tree.rglob("*") if p.is_file()):
        rel = path.relative_to(tree).as_posix()
        if is_host_file(rel):
            files[rel] = path.read_text(encoding="utf-8")
    return files


@functools.lru_cache(maxsize=None)
def _compiler_id(cc: str) -> str:
    try:
        r = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    except OSError as exc:
        raise BuildError(f"host compiler {cc!r} cannot be run: {exc}") from None
    return f"{cc}\n{(r.stdout.splitlines() or [''])[0]}"


def _compiler() -> str:
    return _compiler_id(os.environ.get("HOST_CC", "gcc"))


def key(files: dict[str, str]) -> str:
    """Cache key of a rendered tree (hex SHA-256, 16 digits) for the current host compiler."""
    h = hashlib.sha256(_compiler().encode())
    for path in sorted(files):
        h.update(b"\0" + path.encode() + b"\0" + files[path].encode())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def generator_digest() -> str:
    """SHA-256 of the generator: every .py of the codegen package, every template and the
    versions of Python and of :data:`_GENERATOR_LIBRARIES`."""
    h = hashlib.sha256(sys.version.encode())
    for lib in _GENERATOR_LIBRARIES:
        try:
            h.update(f"\0{lib} {metadata.version(lib)}".encode())
        except metadata.PackageNotFoundError:
            h.update(f"\0{lib} -".encode())
    sources = ((Path(codegen.__file__).parent, "*.py"), (render.template_dir(), "*.j2"))
    for base, pattern in sources:
        for path in sorted(base.rglob(pattern)):
            h.update(b"\0" + path.relative_to(base).as_posix().encode() + b"\0"
                     + path.read_bytes())
    return h.hexdigest()


def design_key(spec: RobotSpec) -> str:
    """Key of a design (hex SHA-256, 16 digits): its values (not where it was read from), the
    generator and the host compiler."""
    h = hashlib.sha256(generator_digest().encode() + b"\0" + _compiler().encode() + b"\0")
    h.update(repr(replace(spec, source="")).encode())
    return h.hexdigest()[:16]


def design_library(spec: RobotSpec, cache_dir: Path | None = None) -> Path | None:
    """The cached library that ``spec`` built before (see :func:`host_library`), or None."""
    root = default_dir() if cache_dir is None else cache_dir
    try:
        k = (root / f"design-{design_key(spec)}").read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    lib = root / k / LIB
    return lib if k.isalnum() and lib.is_file() else None


def _remember(root: Path, spec: RobotSpec, k: str) -> None:
    """Record that ``spec`` builds entry ``k`` (atomically; only speed depends on it)."""
    try:
        replace_file(root / f"design-{design_key(spec)}", k + "\n")
    except OSError:
        pass


def _build(files: dict[str, str], tmp: Path) -> None:
    output.write_tree(tmp / "firmware", files, force=True)
    # BUILD relative to the tree: the Makefile then never sees the (maybe spaced) cache path;
    # the library only, not the host example
    r = subprocess.run(["make", "-s", "-C", str(tmp / "firmware"), "../build/host/libclimbgen.so",
                        "BUILD=../build"], capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"make host failed for the generated firmware:\n{r.stdout}{r.stderr}")


def host_library(files: dict[str, str], cache_dir: Path | None = None,
                 design: RobotSpec | None = None,
                 before_build: Callable[[], None] | None = None) -> Path:
    """The built ``libclimbgen.so`` of the rendered files ``files`` (built now if not cached):
    a whole tree, or only the files :func:`is_host_file` accepts (``render(data,
    only=is_host_file)``, what climbgen renders for it); the key covers the files given.
    ``design``: the spec that rendered ``files``, recorded for :func:`design_library`;
    ``before_build``: called just before the compiler starts (not at all on a hit)."""
    root = default_dir() if cache_dir is None else cache_dir
    k = key(files)
    entry = root / k
    lib = entry / LIB
    if not lib.exists():
        _build_entry(root, k, files, before_build)
    if design is not None:
        _remember(root, design, k)
    return lib


def _build_entry(root: Path, k: str, files: dict[str, str],
                 before_build: Callable[[], None] | None) -> None:
    """Build entry ``k`` of ``root`` from ``files`` unless another process did (flock)."""
    entry = root / k
    lib = entry / LIB
    try:
        root.mkdir(parents=True, exist_ok=True)
        with open(root / f"{k}.lock", "w", encoding="utf-8") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if lib.exists():                   # another process built it while we waited
                return
            tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{k}-", dir=root))
            try:
                if before_build is not None:
                    before_build()
                _build(files, tmp)
                if entry.exists():             # a stale, incomplete entry (no library)
                    shutil.rmtree(entry)
                tmp.rename(entry)
            finally:
                if tmp.exists():
                    shutil.rmtree(tmp, ignore_errors=True)
    except OSError as exc:
        raise output.OutputError(f"build cache {root}: {exc.strerror or exc}") from None
