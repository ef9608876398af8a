"""A per-user cache of compiled templates, so a new process does not recompile them.

Compiling the ~40 templates is about a third of a cold generation.  jinja2 keys each entry by
template name and a checksum of its source, so an edited template is recompiled; the directory
name also carries everything else that changes the compiled code (jinja2 and Python versions,
the environment's options).  Only speed depends on it: if the directory cannot be created or
written, templates are compiled in memory as before.  The directory is the one the firmware build
cache uses too: ``$CLIMBGEN_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/climbgen`` (``~/.cache/climbgen``).
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

import jinja2


def cache_root() -> Path:
    """The climbgen cache directory: $CLIMBGEN_CACHE_DIR, else $XDG_CACHE_HOME/climbgen."""
    explicit = os.environ.get("CLIMBGEN_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "climbgen"


def bytecode_cache(options: dict[str, object]) -> jinja2.BytecodeCache | None:
    """A file bytecode cache for an environment built with ``options``, or None if unusable."""
    root = cache_root()
    key = repr((jinja2.__version__, sys.version, sorted(options.items())))
    directory = root / ("jinja-" + hashlib.sha256(key.encode()).hexdigest()[:16])
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError:
        return None
    return jinja2.FileSystemBytecodeCache(str(directory))
