"""Write climbgen's outputs without ever losing a user's file: the one writer of every command.

The contract (README "Where the outputs go"), for ``climbgen`` (generate), ``climbgen sim``,
``climbgen identify`` and every other command that writes:

- The directory the user named is never replaced, deleted, moved or re-permissioned.  It is
  created (with its parents) if it does not exist, otherwise used as it is: its inode, mode and
  owner stay.  A symlink to a directory is written *through* (the files land in the link's
  target, the link stays a link); a dangling symlink is refused.
- Only climbgen's own files are touched: the files a command writes, and, for a generated
  tree, the stale generated files of an earlier run (recognised by their banner).  Every other
  file (no banner) is left exactly as it is: never copied, moved, re-permissioned or rewritten.
- Everything is validated first (target paths, hand edits, foreign files in the way), then every
  new file is *staged*: written in full beside its target (``.<name>.<random>.climbgen-tmp``)
  and fsynced.  A failure while staging (a full disk, a permission) removes the staged files and
  leaves every target as it was.  Then each target is replaced on its own with one rename
  (atomic on POSIX), the stale files are removed and the touched directories are fsynced.
- A kill at any moment therefore leaves every file either fully old or fully new, never
  missing or half-written; the temporary files a killed run leaves behind are recognised by name
  and removed by the next run into the same directory.

Use :func:`write_files` for a set of named files (``{path: text or bytes}``), or
:func:`write_tree` for a generated tree ({relative path: text} with banners).  Failures raise
:class:`OutputError` with one line naming the option and the path.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from . import png_banner
from .render import HASH_TAG, body_hash, json_hash, split_banner

#: suffix of the temporary files staged beside their targets
TMP_SUFFIX = ".climbgen-tmp"


class OutputError(RuntimeError):
    """An output cannot be written as asked; nothing was changed."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


#: a banner's hash sits in a file's first lines: a file without it there is not climbgen's
#: (and is not read further: a user's 300 MB file costs one short read)
HEAD_BYTES = 16384


def _state(path: Path) -> str:
    """'generated', 'edited' or 'foreign' for an existing file."""
    png = path.name.endswith(".png")
    try:
        if not path.is_file() or path.is_symlink():
            return "foreign"
        with open(path, "rb") as fh:
            head = fh.read(HEAD_BYTES)
            if (png_banner.KEYWORD if png else HASH_TAG.encode()) not in head:
                return "foreign"
            data = head + fh.read()
        if png:  # the plots carry their hash in a tEXt chunk (climbgen.codegen.png_banner)
            recorded, actual = png_banner.hashes(data)
            if recorded is None:
                return "foreign"
            return "generated" if recorded == actual else "edited"
        text = data.decode("utf-8")
    except (UnicodeDecodeError, OSError):
        return "foreign"
    if path.name.endswith(".json"):
        recorded, actual = json_hash(text)
    else:
        recorded, body = split_banner(text)
        actual = body_hash(body) if recorded else ""
    if recorded is None:
        return "foreign"
    return "generated" if recorded == actual else "edited"


def is_generated(path: Path) -> bool:
    """True for a file with a climbgen banner (generated, possibly edited by hand since)."""
    return _state(path) != "foreign"


def _writable(directory: Path) -> bool:
    """Whether a file can be created in ``directory``: tried (os.access is wrong for root and
    for read-only mounts); the probe file is removed at once."""
    try:
        fd, name = tempfile.mkstemp(prefix=".climbgen-probe-", dir=directory)
    except OSError:
        return False
    os.close(fd)
    try:
        os.unlink(name)
    except OSError:
        pass
    return True


def check_dir(out: Path, option: str = "--out", target: Path | None = None) -> None:
    """``out`` is, or can be created as, a writable directory.  Raises OutputError.

    ``target``: the file the directory is for (named in the error instead of ``out``).
    """
    name = f"{option} {out if target is None else target}"
    if out.is_symlink() and not out.exists():
        raise OutputError(f"{name}: {out} is a symlink to {os.readlink(out)}, which does not "
                          "exist (climbgen writes through a symlink, never replaces it)")
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"{name}: {out} exists and is not a directory")
        if not _writable(out):
            raise OutputError(f"{name}: directory {out} is not writable")
        return
    probe = out.parent
    while not probe.exists() and probe != probe.parent:
        if probe.is_symlink():
            raise OutputError(f"{name}: {probe} is a dangling symlink")
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{name}: {probe} is a file, not a directory")
    if not _writable(probe):
        raise OutputError(f"{name}: {probe} is not writable")


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _fsync_dir(path: Path) -> None:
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


@dataclass
class _Commit:
    """One write: staged temporaries, then renames, then removals (see the module doc)."""

    option: Mapping[Path, str] | str
    created_dirs: list[Path] = field(default_factory=list)
    staged: list[tuple[Path, Path]] = field(default_factory=list)   # (temporary, target)

    def name(self, path: Path) -> str:
        if isinstance(self.option, str):
            return self.option
        return self.option.get(path, "--out")

    def mkdirs(self, directory: Path) -> None:
        missing = []
        probe = directory
        while not probe.is_dir():
            missing.append(probe)
            if probe == probe.parent:
                break
            probe = probe.parent
        for d in reversed(missing):
            d.mkdir()
            self.created_dirs.append(d)

    def stage(self, target: Path, data: bytes) -> None:
        self.mkdirs(target.parent)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TMP_SUFFIX,
                                        dir=target.parent)
        tmp = Path(tmp_name)
        self.staged.append((tmp, target))
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            mode = stat.S_IMODE(os.stat(target, follow_symlinks=False).st_mode) \
                if target.is_file() and not target.is_symlink() else _umask_mode()
        except OSError:
            mode = _umask_mode()
        os.chmod(tmp, mode)

    def rollback(self) -> None:
        for tmp, _ in self.staged:
            try:
                tmp.unlink()
            except OSError:
                pass
        for d in reversed(self.created_dirs):
            try:
                d.rmdir()
            except OSError:
                pass

    def run(self, files: Mapping[Path, bytes], stale: list[Path] = (), stop: Path | None = None
            ) -> None:
        """Stage every file, rename each into place, remove ``stale``, fsync directories."""
        current = None
        try:
            for target, data in files.items():
                current = target
                self.stage(target, data)
        except OSError as exc:
            self.rollback()
            raise OutputError(f"{self.name(current)} {current}: cannot write "
                              f"({_reason(exc)}); nothing was changed") from None
        except BaseException:  # Ctrl-C while staging: nothing was replaced yet
            self.rollback()
            raise
        touched: set[Path] = set()
        for tmp, target in self.staged:
            try:
                os.replace(tmp, target)
            except OSError as exc:  # not expected once staged beside the target
                self.rollback()
                raise OutputError(f"{self.name(target)} {target}: cannot replace "
                                  f"({_reason(exc)})") from None
            touched.add(target.parent)
        for path in stale:
            try:
                path.unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise OutputError(f"{self.name(path)} {path}: cannot remove the stale "
                                  f"generated file ({_reason(exc)})") from None
            touched.add(path.parent)
            _prune_empty(path.parent, stop)
        for d in touched:
            if d.exists():
                _fsync_dir(d)
        for d in {d.parent for d in self.created_dirs}:
            _fsync_dir(d)


def _prune_empty(directory: Path, stop: Path | None) -> None:
    """Remove ``directory`` and its parents up to (not including) ``stop`` while empty."""
    if stop is None:
        return
    while directory != stop and stop in directory.parents:
        try:
            directory.rmdir()
        except OSError:
            return
        directory = directory.parent


def _encode(data: bytes | str) -> bytes:
    return data.encode("utf-8") if isinstance(data, str) else data


def _leftovers(directory: Path, recursive: bool) -> list[Path]:
    """Temporary files a killed run left in ``directory``."""
    if not directory.is_dir():
        return []
    pattern = f".*{TMP_SUFFIX}"
    found = directory.rglob(pattern) if recursive else directory.glob(pattern)
    return [p for p in found if p.is_file() and not p.is_symlink()]


def write_files(files: Mapping[Path, bytes | str], option: Mapping[Path, str] | str = "--out"
                ) -> None:
    """Write each ``{path: text or bytes}`` atomically (text as UTF-8), all or nothing staged.

    ``option`` names the command-line option of the paths in errors (one name, or one per path).
    An existing target keeps its permission bits, a symlink to a file is written through (the
    link stays); an existing directory in the way, or a file where a directory has to be, is an
    error before anything is written.
    """
    # a symlink to a file is written through too (its target is replaced, the link stays)
    through = {p: p.resolve() if p.is_symlink() and p.is_file() else p for p in files}
    if not isinstance(option, str):
        option = {through[p]: name for p, name in option.items() if p in through}
    files = {through[p]: data for p, data in files.items()}
    commit = _Commit(option)
    for path in files:
        if path.is_dir():
            raise OutputError(f"{commit.name(path)} {path}: is a directory")
        check_dir(path.parent if str(path.parent) else Path("."), commit.name(path), path)
    stale = [t for p in files for t in _leftovers(p.parent, False)
             if t.name.startswith(f".{p.name}.")]
    commit.run({p: _encode(d) for p, d in files.items()}, stale)


def check(out: Path, files: Mapping[str, str | bytes], force: bool, option: str = "--out"
          ) -> list[Path]:
    """Validate a tree write; return the stale generated files to remove.  Raises OutputError.

    Refused without ``force``: a file to be written that was edited by hand (its body no longer
    matches its banner hash) or that is not climbgen's (no banner), and a stale generated file
    edited by hand.  Always refused: a directory or a user's file where a generated file or
    directory has to go.
    """
    check_dir(out, option)
    problems: list[str] = []
    dirs = {Path(rel).parent for rel in files}
    for d in sorted({a for d in dirs for a in (d, *d.parents)} - {Path(".")}):
        p = out / d
        if p.exists() and not p.is_dir():
            problems.append(f"{d.as_posix()} is a file, where climbgen writes a directory")
    for rel in files:
        p = out / rel
        if p.is_dir():
            problems.append(f"{rel} is a directory, where climbgen writes a file")
    if problems or not out.is_dir():
        if problems:
            raise OutputError(f"{option} {out}: " + "; ".join(problems))
        return []
    stale: list[Path] = []
    for path in sorted(p for p in out.rglob("*") if p.is_file() or p.is_symlink()):
        rel = path.relative_to(out).as_posix()
        if path.name.endswith(TMP_SUFFIX) and path.name.startswith("."):
            stale.append(path)            # left by a killed run
            continue
        state = _state(path)
        if rel in files:
            if state == "edited" and not force:
                problems.append(f"{rel} was edited by hand (its body no longer matches its "
                                "banner hash)")
            elif state == "foreign" and not force:
                problems.append(f"{rel} was not generated by climbgen")
        elif state == "generated" or (state == "edited" and force):
            stale.append(path)
        elif state == "edited":
            problems.append(f"{rel} is a stale generated file that was edited by hand")
    if problems:
        raise OutputError(f"{option} {out}: refusing to overwrite: " + "; ".join(problems)
                          + " (use --force to overwrite)")
    return stale


def write_tree(out: Path, files: Mapping[str, str | bytes], force: bool = False,
               option: str = "--out") -> None:
    """Write a generated tree ``{relative path: text, or bytes for the PNG plots}`` into the
    directory ``out``.

    Stale generated files of an earlier run are removed; everything else in ``out`` is left
    alone (module doc).
    """
    stale = check(out, files, force, option)
    commit = _Commit(option)
    commit.run({out / rel: _encode(text) for rel, text in files.items()}, stale,
               stop=out)
