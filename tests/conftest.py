"""Shared fixtures: the paper robot's design, a generated tree, and a C build helper."""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from codegen import config, pipeline, render  # noqa: E402
from codegen.firmware_data import WARN_FLAGS  # noqa: E402

STRICT = list(WARN_FLAGS)   # the one warning set (codegen/firmware_data.py)
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
_OWN_CACHE: list[str] = []


def pytest_configure(config: pytest.Config) -> None:
    """One firmware build cache for the session (and the CLIs it starts), not the user's."""
    if "CLIMBGEN_CACHE_DIR" not in os.environ:
        import tempfile

        _OWN_CACHE.append(tempfile.mkdtemp(prefix="climbgen-test-cache-"))
        os.environ["CLIMBGEN_CACHE_DIR"] = _OWN_CACHE[0]


def pytest_unconfigure(config: pytest.Config) -> None:
    for d in _OWN_CACHE:
        shutil.rmtree(d, ignore_errors=True)


def need_tool(name: str) -> str:
    """Path of a tool; skip without it locally, fail without it in CI."""
    path = shutil.which(name)
    if path is None:
        if IN_CI:
            pytest.fail(f"{name} is required in CI but not installed")
        pytest.skip(f"{name} not installed")
    return path


def need_target(name: str):  # -> sim.pil.targets.Target
    """A target of the cross-run harness, if its toolchain is installed: skip without it
    locally, fail in CI."""
    from sim.pil import targets

    t = targets.TARGETS[name]
    for tool in t.tools:
        need_tool(tool)
    missing = t.missing()
    if missing:
        if IN_CI:
            pytest.fail(f"{name}: {missing} required in CI")
        pytest.skip(f"{name}: missing {missing}")
    return t


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``climbgen ARGS`` in this process (``codegen.cli.main``, the console script's function):
    the exit status and what it printed, as a subprocess would report them, without paying
    for a new interpreter and its imports on every call."""
    from codegen.cli import main

    out, err = io.StringIO(), io.StringIO()
    before = Path.cwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(list(args))
            except SystemExit as exc:
                rc = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(before)
    return subprocess.CompletedProcess(["climbgen", *args], rc, out.getvalue(), err.getvalue())


@pytest.fixture(scope="session")
def paper_spec() -> config.RobotSpec:
    return config.paper_robot()


@pytest.fixture(scope="session")
def paper_data(paper_spec: config.RobotSpec) -> dict:
    return pipeline.build(paper_spec)


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., tuple[Any, dict]]:
    """``paper_run(name, feedforward=None)``: (trace, metrics) of ``sim.cosim.run`` of the
    built-in scenario ``name`` (``scenarios.BUILTIN`` or ``FAULT_BUILTIN``) on the paper robot,
    run once per session whichever test asks first (the runs are deterministic)."""
    from sim import cosim, scenarios

    work = tmp_path_factory.mktemp("paper_runs")
    spec = config.paper_robot()
    done: dict[tuple[str, bool | None], tuple[Any, dict]] = {}

    def run(name: str, feedforward: bool | None = None) -> tuple[Any, dict]:
        if (name, feedforward) not in done:
            sc = {**scenarios.BUILTIN, **scenarios.FAULT_BUILTIN}[name]
            done[name, feedforward] = cosim.run(sc, spec, work, feedforward=feedforward)
        return done[name, feedforward]

    return run


def write_tree(files: dict[str, str], out: Path) -> Path:
    for rel, text in files.items():
        p = out / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return out


@pytest.fixture(scope="session")
def paper_tree(paper_data: dict, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tree(render.render(paper_data), tmp_path_factory.mktemp("paper_fw"))


def build_shared(sources: list[Path], out: Path, include: list[Path],
                 extra: list[str] | None = None) -> ctypes.CDLL:
    """Compile C sources into a shared library with the strict flag set and load it."""
    cmd = ["gcc", *STRICT, "-O2", "-shared", "-fPIC", *(f"-I{i}" for i in include),
           *(extra or []), *map(str, sources), "-o", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return ctypes.CDLL(str(out))
