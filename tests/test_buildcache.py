"""The build cache of the host library (sim/buildcache.py): a design seen before is neither
derived nor built again; a changed design, template or compiler builds anew."""

from __future__ import annotations

import multiprocessing
import os
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from conftest import ROOT

from climbgen.codegen import config, output, pipeline, render
from climbgen.sim import buildcache, cosim


def _counting(monkeypatch: pytest.MonkeyPatch, make: bool) -> list[dict[str, str]]:
    """The file sets the cache built (one per build); ``make``: really build, else write the
    tree and an empty library (what is cached and when is the question, not the compiler)."""
    seen: list[dict[str, str]] = []
    real = buildcache._build

    def counting(files: dict[str, str], tmp: Path) -> None:
        seen.append(files)
        if make:
            real(files, tmp)
            return
        output.write_tree(tmp / "firmware", files, force=True)
        (tmp / buildcache.LIB).parent.mkdir(parents=True)
        (tmp / buildcache.LIB).write_bytes(b"")
    monkeypatch.setattr(buildcache, "_build", counting)
    return seen


@pytest.fixture
def builds(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, str]]:
    """The builds of the cache, made by :func:`_counting` without the compiler."""
    return _counting(monkeypatch, make=False)


def _no_derivation(spec: config.RobotSpec) -> dict:
    raise AssertionError("a design in the cache was derived again")


def test_unchanged_design_is_loaded_without_deriving_or_building(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    builds = _counting(monkeypatch, make=True)
    cache = tmp_path / "cache dir with spaces"
    spec = config.paper_robot()
    lib = cosim.firmware_for(spec, True, cache)
    assert lib.is_file() and len(builds) == 1
    # only the host library's files are in the entry, and only the library was built
    tree = lib.parents[2] / "firmware"
    assert {p.relative_to(tree).as_posix() for p in tree.rglob("*") if p.is_file()} == {
        p for p in render.render(pipeline.build(spec)) if buildcache.is_host_file(p)}
    assert sorted(p.name for p in lib.parent.iterdir()) == ["libclimbgen.so"]
    monkeypatch.setattr(pipeline, "build", _no_derivation)
    # the same values read from elsewhere are the same design
    assert cosim.firmware_for(replace(spec, source="elsewhere.toml"), True, cache) == lib
    assert len(builds) == 1
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]   # no temporary left


def test_changed_design_builds_a_new_library(tmp_path: Path, builds: list[dict[str, str]]) -> None:
    spec = config.paper_robot()
    first = cosim.firmware_for(spec, True, tmp_path)
    faster = replace(spec, axes=tuple(replace(ax, pole=ax.pole * 1.1) for ax in spec.axes))
    assert cosim.firmware_for(faster, True, tmp_path) != first
    assert cosim.firmware_for(spec, False, tmp_path) != first         # feedforward off
    assert len(builds) == 3
    assert cosim.firmware_for(faster, True, tmp_path).is_file() and len(builds) == 3


def _fresh_environment() -> None:
    render.environment.cache_clear()
    buildcache.generator_digest.cache_clear()


def test_changed_template_builds_anew(tmp_path: Path, builds: list[dict[str, str]],
                                      monkeypatch: pytest.MonkeyPatch,
                                      request: pytest.FixtureRequest) -> None:
    spec = config.paper_robot()
    cache = tmp_path / "cache"
    first = cosim.firmware_for(spec, True, cache)
    templates = tmp_path / "templates"
    shutil.copytree(render.template_dir(), templates)
    monkeypatch.setattr(render, "template_dir", lambda: templates)
    _fresh_environment()
    request.addfinalizer(_fresh_environment)        # before monkeypatch restores template_dir
    # an unchanged copy of the templates: the same design, nothing built
    assert cosim.firmware_for(spec, True, cache) == first and len(builds) == 1
    src = templates / "gpi_controller.c.j2"
    src.write_text(src.read_text() + "/* an edited template */\n")
    _fresh_environment()
    edited = cosim.firmware_for(spec, True, cache)
    assert edited != first and len(builds) == 2
    assert "an edited template" in builds[-1]["gpi_controller.c"]


def test_changed_compiler_builds_anew(tmp_path: Path, builds: list[dict[str, str]],
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    spec = config.paper_robot()
    first = cosim.firmware_for(spec, True, tmp_path)
    monkeypatch.setenv("HOST_CC", "cc")            # the same gcc, by another name
    assert cosim.firmware_for(spec, True, tmp_path) != first and len(builds) == 2


def test_a_removed_entry_is_rebuilt(tmp_path: Path, builds: list[dict[str, str]]) -> None:
    spec = config.paper_robot()
    lib = cosim.firmware_for(spec, True, tmp_path)
    shutil.rmtree(lib.parents[2])
    assert cosim.firmware_for(spec, True, tmp_path) == lib and lib.is_file()
    assert len(builds) == 2


def test_before_build_runs_only_when_the_compiler_does(tmp_path: Path,
                                                       builds: list[dict[str, str]]) -> None:
    calls: list[int] = []
    spec = config.paper_robot()
    cosim.firmware_for(spec, True, tmp_path, before_build=lambda: calls.append(len(builds)))
    assert calls == [0] and len(builds) == 1               # once, before the build
    cosim.firmware_for(spec, True, tmp_path, before_build=lambda: calls.append(-1))
    assert calls == [0]


def _build_in_child(files: dict[str, str], cache: Path, start: Any, out: Any) -> None:
    """A process of the race below: wait for the start signal, ask for the library, report
    its path (or the error)."""
    start.wait()
    try:
        out.put(str(buildcache.host_library(files, cache)))
    except Exception as exc:                       # reported to the test, not lost in a child
        out.put(f"error: {exc}")


def test_processes_asking_at_once_share_one_build(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The cache is shared between processes (every pytest-xdist worker, campaign workers):
    four processes that miss the same entry at the same moment build it once, all get the
    complete library, and no temporary is left.  The build is slow on purpose (0.3 s), so
    without the lock every process would build."""
    built = tmp_path / "builds"
    built.mkdir()

    def slow(files: dict[str, str], tmp: Path) -> None:
        (built / str(os.getpid())).touch()
        time.sleep(0.3)
        output.write_tree(tmp / "firmware", files, force=True)
        (tmp / buildcache.LIB).parent.mkdir(parents=True)
        (tmp / buildcache.LIB).write_bytes(b"library")
    monkeypatch.setattr(buildcache, "_build", slow)
    ctx = multiprocessing.get_context("fork")          # the children inherit the slow build
    start, out = ctx.Event(), ctx.Queue()
    cache = tmp_path / "shared cache"
    files = {"Makefile": "all:\n", "climbgen.c": "int climbgen_x;\n"}
    procs = [ctx.Process(target=_build_in_child, args=(files, cache, start, out))
             for _ in range(4)]
    for p in procs:
        p.start()
    start.set()
    libs = {out.get(timeout=60) for _ in procs}
    for p in procs:
        p.join(timeout=60)
    assert len(list(built.iterdir())) == 1, libs           # one build, however many asked
    (lib,) = libs
    assert Path(lib).read_bytes() == b"library"
    assert Path(lib) == buildcache.host_library(files, cache)
    assert not [p.name for p in cache.iterdir() if p.name.startswith(".")]


WARM_SIM = """
import sys
from climbgen import cli
from climbgen.codegen import pipeline

def derive(spec):
    raise SystemExit("derived again")

pipeline.build = derive
sys.exit(cli.main(["sim", "--scenario", "case2", "--out", sys.argv[1]]))
"""


@pytest.mark.slow  # a new interpreter
def test_warm_sim_in_a_new_process_derives_nothing(tmp_path: Path, build_cache: Path) -> None:
    """The design key is the same in another process: a design built before is simulated there
    without being derived (pipeline.build would exit)."""
    cosim.firmware_for(config.paper_robot(), True, build_cache)
    env = {**os.environ, "CLIMBGEN_CACHE_DIR": str(build_cache), "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-c", WARM_SIM, str(tmp_path / "sim")], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sim" / "case2.png").stat().st_size > 10000


def test_a_generated_tree_on_disk_is_the_entry_of_its_design(tmp_path: Path,
                                                              builds: list[dict[str, str]]) -> None:
    """The PIL tick's co-simulation asks for a tree's library by the tree's files on disk
    (tree_files): the same entry as ``climbgen sim``'s rendering of that design, and an edited
    file a new one."""
    spec = config.paper_robot()
    data = pipeline.build(spec)
    tree = tmp_path / "fw"
    output.write_tree(tree, render.render(data))
    (tree / "COST.md").write_text("not a host file\n")
    files = buildcache.tree_files(tree)
    assert files == render.render(data, only=buildcache.is_host_file)
    lib = buildcache.host_library(files, tmp_path / "cache")
    assert buildcache.host_library(render.render(data, only=buildcache.is_host_file),
                                   tmp_path / "cache") == lib and len(builds) == 1
    cfg = tree / "climbgen_config.h"
    cfg.write_text(cfg.read_text() + "/* edited */\n")
    assert buildcache.host_library(buildcache.tree_files(tree), tmp_path / "cache") != lib
    assert len(builds) == 2
