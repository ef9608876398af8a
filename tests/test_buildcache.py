"""The build cache of the host library (sim/buildcache.py): a design seen before is neither
derived nor built again; a changed design, template or compiler builds anew."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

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
