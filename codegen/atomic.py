"""The one way climbgen writes a file: staged beside its target, fsynced, renamed into place.

:func:`stage_beside` writes the new content in full into a temporary file in the target's
directory (``.<name>.<random>.climbgen-tmp``), fsyncs it and gives it the target's permission
bits (or the umask's for a new file); :func:`replace_file` then renames it over the target
(atomic on POSIX) and fsyncs the directory.  A reader, or a run killed at any moment, sees the
old file or the new one, never a half-written one.  codegen/output.py builds the user-facing
contract on these two (validation first, all files staged before the first rename); the caches
(codegen/symbolic_cache.py, sim/buildcache.py) call :func:`replace_file` directly.  Standard
library only, so that any module may use it without importing the renderer.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

#: suffix of the temporary files staged beside their targets
TMP_SUFFIX = ".climbgen-tmp"


def umask_mode() -> int:
    """The permission bits of a new file under the process umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def fsync_dir(path: Path) -> None:
    """fsync a directory (its entries); silently nothing where the system does not allow it."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def stage_beside(target: Path, data: bytes) -> Path:
    """Write ``data`` into a fsynced temporary file beside ``target``; return its path.

    The directory must exist.  On an OSError the temporary file is removed and the error
    raised."""
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TMP_SUFFIX,
                                    dir=target.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            mode = stat.S_IMODE(os.stat(target, follow_symlinks=False).st_mode) \
                if target.is_file() and not target.is_symlink() else umask_mode()
        except OSError:
            mode = umask_mode()
        os.chmod(tmp, mode)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


def replace_file(target: Path, data: bytes | str) -> None:
    """Write ``target`` atomically (text as UTF-8): stage beside it, rename, fsync the
    directory; parent directories are created.  Raises OSError (nothing half-written)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = stage_beside(target, data.encode("utf-8") if isinstance(data, str) else data)
    try:
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(target.parent)
