"""The Arduino library as an output: ``climbgen --arduino DIR`` and ``--arduino-zip FILE``.

The generated tree (``firmware/``) holds every source once.  The Arduino IDE (library format
1.5) and PlatformIO compile only what is under a library's ``src/``, so the library is an
arrangement of the tree's own files, each copied byte for byte (banner and hash included: the
writer of :mod:`climbgen.codegen.output` recognises them in DIR exactly as in the tree):

==================================  ===================================================
library                             generated tree
==================================  ===================================================
``library.properties``              ``ports/avr/library.properties`` (Arduino 1.5)
``library.json``                    ``ports/avr/library.json`` (PlatformIO, framework arduino)
``README.md``                       ``ports/avr/README.md``
``examples/<name>/<name>.ino``      ``ports/avr/examples/<name>/<name>.ino``
``src/<file>``                      every top-level ``.c``/``.h`` and the AVR port's own
                                    (``ports/avr/hal_avr.c``, ``avr_port.h``)
==================================  ===================================================

``ports/avr/main.c`` (the bare-metal example with its own ``main()``) is not part of the
library: the Arduino core has the ``main()``.  :func:`layout` is pure (a mapping in, a mapping
out); :func:`zip_bytes` makes the zip the IDE's *Add .ZIP Library* takes, the same bytes for the
same tree (fixed timestamps, modes and order).  :func:`check_outputs` and :func:`write` write
both through :mod:`climbgen.codegen.output` (the contract of ``--out``); :func:`zip_state`
recognises a zip climbgen wrote by the hash in its archive comment.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TypeVar

from . import output
from .render import HASH_TAG

#: the library's folder name (library.properties ``name``), also the zip's top folder
LIBRARY_NAME = "climbgen"
PORT_DIR = "ports/avr/"
#: the AVR port's bare-metal example: not in the library (the Arduino core has main())
NOT_IN_LIBRARY = frozenset({"ports/avr/main.c"})
#: the files of PORT_DIR that keep their place at the top of the library
_TOP = ("library.properties", "library.json", "README.md")
#: a zip entry's timestamp: the earliest the format can hold (no build time in the bytes)
ZIP_DATE = (1980, 1, 1, 0, 0, 0)

T = TypeVar("T", str, bytes)


class NoArduinoPort(ValueError):
    """The tree has no AVR port (the robot has more axes than the ATmega328P drives)."""


def library_path(tree_path: str) -> str | None:
    """Where a file of the generated tree goes in the library (None: not in the library)."""
    if "/" not in tree_path:
        return f"src/{tree_path}" if tree_path.endswith((".c", ".h")) else None
    if not tree_path.startswith(PORT_DIR) or tree_path in NOT_IN_LIBRARY:
        return None
    rest = tree_path[len(PORT_DIR):]
    if rest in _TOP or rest.startswith("examples/"):
        return rest
    if "/" not in rest and rest.endswith((".c", ".h")):
        return f"src/{rest}"
    return None


def layout(files: Mapping[str, T]) -> dict[str, T]:
    """The library ``{library path: content}`` of a generated tree ``{tree path: content}``.

    Raises :class:`NoArduinoPort` when the tree has no ``ports/avr/library.properties``."""
    if f"{PORT_DIR}library.properties" not in files:
        raise NoArduinoPort("the tree has no AVR port (ports/avr/library.properties), so no "
                            "Arduino library")
    out: dict[str, T] = {}
    for rel, content in files.items():
        dest = library_path(rel)
        if dest is not None:
            out[dest] = content
    return dict(sorted(out.items()))


def from_tree(tree: Path) -> dict[str, bytes]:
    """The library of a generated tree on disk (its files' bytes, nothing else read)."""
    files = {p.relative_to(tree).as_posix(): p
             for p in sorted(tree.rglob("*")) if p.is_file()}
    wanted = {rel: path for rel, path in files.items() if library_path(rel) is not None}
    return layout({rel: path.read_bytes() for rel, path in wanted.items()})


def _encode(content: str | bytes) -> bytes:
    return content.encode("utf-8") if isinstance(content, str) else content


def entries_hash(entries: Mapping[str, bytes]) -> str:
    """SHA-256 over the zip's entries (name and content, in order): its recorded hash."""
    h = hashlib.sha256()
    for name, data in entries.items():
        h.update(name.encode("utf-8") + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


def zip_bytes(library: Mapping[str, str | bytes], version: str,
              name: str = LIBRARY_NAME) -> bytes:
    """The library as a zip with one top folder ``name/`` (what the Arduino IDE installs).

    Deterministic: entries sorted, folders first in each path, timestamps :data:`ZIP_DATE`,
    modes 0644/0755, stored (not deflated: deflate's bytes can change with the zlib
    version, and the same inputs must give the same bytes on every machine); the archive comment carries the banner and the entries'
    hash (:func:`entries_hash`), by which a later run recognises the zip as climbgen's."""
    files = {f"{name}/{rel}": _encode(content) for rel, content in sorted(library.items())}
    dirs = sorted({f"{name}/"} | {p[: i + 1] for p in files for i, c in enumerate(p)
                                  if c == "/"})
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for d in dirs:
            info = zipfile.ZipInfo(d, ZIP_DATE)
            info.create_system = 3                              # Unix: the modes below apply
            info.external_attr = (0o40755 << 16) | 0x10        # directory
            zf.writestr(info, b"")
        for path, data in files.items():
            info = zipfile.ZipInfo(path, ZIP_DATE)
            info.create_system = 3
            info.external_attr = 0o100644 << 16
            info.compress_type = zipfile.ZIP_STORED     # deflate's bytes vary with zlib
            zf.writestr(info, data)
        zf.comment = (f"{name}: generated by climbgen {version}. DO NOT EDIT: regenerate it "
                      f"instead.\n{HASH_TAG}: {entries_hash(files)}\n").encode("utf-8")
    return buf.getvalue()


def zip_state(path: Path) -> str:
    """'absent', 'generated', 'edited' (a climbgen zip whose entries changed) or 'foreign'."""
    if not path.exists() and not path.is_symlink():
        return "absent"
    try:
        with zipfile.ZipFile(path) as zf:     # reads only the end of a file that is no zip
            comment = zf.comment.decode("utf-8", "replace")
            recorded = next((line.split(": ", 1)[1] for line in comment.splitlines()
                             if line.startswith(f"{HASH_TAG}: ")), None)
            if recorded is None:              # a user's zip: its entries are not read
                return "foreign"
            entries = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
    except (OSError, zipfile.BadZipFile, ValueError):
        return "foreign"
    return "generated" if recorded == entries_hash(entries) else "edited"


def check_outputs(library: Mapping[str, str | bytes], directory: Path | None,
                  zip_file: Path | None, force: bool, version: str) -> bytes | None:
    """Validate ``--arduino DIR`` and ``--arduino-zip FILE`` before anything is written (the
    contract of :mod:`climbgen.codegen.output`); returns the zip's bytes (None without a zip).

    ``version``: the climbgen version named in the zip's banner.  Raises OutputError (exit 1):
    a hand-edited or foreign file in DIR, a file at FILE that is not a climbgen zip (or one
    whose entries changed) without ``force``, a directory at FILE."""
    if directory is not None:
        output.check(directory, library, force, option="--arduino")
    if zip_file is None:
        return None
    if zip_file.is_dir():
        raise output.OutputError(f"--arduino-zip {zip_file}: is a directory")
    output.check_dir(zip_file.parent if str(zip_file.parent) else Path("."), "--arduino-zip",
                     zip_file)
    state = zip_state(zip_file)
    if state == "foreign" and not force:
        raise output.OutputError(f"--arduino-zip {zip_file}: refusing to overwrite a file that "
                                 "climbgen did not write (use --force to overwrite)")
    if state == "edited" and not force:
        raise output.OutputError(f"--arduino-zip {zip_file}: refusing to overwrite: its entries "
                                 "no longer match its recorded hash (use --force to overwrite)")
    return zip_bytes(library, version)


def write(library: Mapping[str, str | bytes], directory: Path | None, zip_file: Path | None,
          force: bool, zipped: bytes | None) -> None:
    """Write what :func:`check_outputs` validated, each through :mod:`climbgen.codegen.output`."""
    if directory is not None:
        output.write_tree(directory, library, force=force, option="--arduino")
    if zip_file is not None and zipped is not None:
        output.write_files({zip_file: zipped}, "--arduino-zip")
