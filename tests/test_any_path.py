"""Any path: a copy of the repository under ``dir with spaces/éà`` generates, co-simulates (which
builds the generated tree with its Makefile) and runs its make targets (dry) with spaces and
non-ASCII letters in the project path, the output path and the config path.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, need_tool
from climbgen.sim import harness

pytestmark = pytest.mark.slow  # a copy of the repository, co-simulated

ROBOT = "pole = -45\n[axes.left]\nA = 159\nB = 11\ncounts_per_rev = 1200\n"
SHORT = 'name = "short"\nduration_s = 0.2\n[[moves]]\ntarget_rad = 0.2\nduration_s = 0.15\n'


@pytest.fixture(scope="module")
def copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The repository's files (git ls-files: tracked and new) under a path with spaces."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                             "--exclude-standard"], cwd=ROOT, capture_output=True, check=True)
    dest = tmp_path_factory.mktemp("any-path") / "dir with spaces" / "éà" / "climb gen"
    for rel in sorted(set(listed.stdout.decode().split("\0")) - {""}):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    (dest / "cfg é").mkdir()
    (dest / "cfg é" / "robot é.toml").write_text(ROBOT, encoding="utf-8")
    (dest / "cfg é" / "short é.toml").write_text(SHORT, encoding="utf-8")
    return dest


def _run(cmd: list[str], cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def generated(copy: Path) -> Path:
    """``climbgen --config "cfg é/robot é.toml" --out "out é/b 1/firmware"`` in the copy."""
    r = _run([sys.executable, "-m", "climbgen", "--config", "cfg é/robot é.toml", "--out",
              "out é/b 1/firmware"], copy)
    assert r.returncode == 0, r.stderr
    return copy / "out é" / "b 1" / "firmware"


def test_build_and_simulate(copy: Path, generated: Path) -> None:
    need_tool("make")
    need_tool("gcc")
    assert (generated / "REPORT.md").is_file()
    r = _run(["make", "-s", "-C", str(generated), "host", "BUILD=../b é 2"], copy)
    assert r.returncode != 0 and "make cannot build into a path with spaces" in r.stderr
    # a build directory beside the tree whose own name has spaces: built elsewhere, copied
    lib = harness.build_host(generated, generated.parent / "b é 3")
    assert lib.is_file() and lib.parent.parent == (generated.parent / "b é 3").resolve()
    # the co-simulation builds its firmware with make -C "<out>/work/firmware-<hash>" host
    r = _run([sys.executable, "-m", "climbgen", "--config", str(copy / "cfg é" /
                                                                   "robot é.toml"),
              "sim", "--scenario", "cfg é/short é.toml", "--out", "res é/sim 1"], copy)
    assert r.returncode == 0, r.stderr
    res = copy / "res é" / "sim 1"
    assert list(json.loads((res / "metrics.json").read_text())["scenarios"]) == ["short"]
    assert (res / "short.png").is_file() and (res / "short.csv").is_file()


def test_make_targets_dry_run(copy: Path, generated: Path) -> None:
    """`make -n` of the main targets in the copy with an OUT that has spaces (the recursive
    make of `run` into the generated tree is executed, with -n)."""
    need_tool("make")
    r = _run(["make", "-n", "run", "sim", "test", "golden", "bench", "pil", "cost", "longrun",
              "fuzz", "clean", "OUT=out é/b 1"], copy)
    assert r.returncode == 0, r.stdout + r.stderr
    assert '--out "out é/b 1/sim"' in r.stdout and 'rm -rf "out é/b 1"' in r.stdout
