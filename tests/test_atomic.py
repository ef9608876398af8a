"""The one atomic file writer (codegen/atomic.py) that output.py, the caches and sim use."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from climbgen.codegen import atomic


def test_replace_keeps_the_mode_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "dir with space" / "état.json"
    atomic.replace_file(target, "old\n")                     # parents created
    assert stat.S_IMODE(target.stat().st_mode) == atomic.umask_mode()
    os.chmod(target, 0o600)
    atomic.replace_file(target, b"new\n")
    assert target.read_bytes() == b"new\n"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
    assert sorted(p.name for p in target.parent.iterdir()) == ["état.json"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    target = tmp_path / "metrics.json"
    target.write_text("old")

    def full_disk(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full_disk)
    with pytest.raises(OSError):
        atomic.replace_file(target, "new")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]
