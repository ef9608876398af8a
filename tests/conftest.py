"""Shared fixtures: the paper robot's design, a generated tree, and a C build helper."""

from __future__ import annotations

import contextlib
import copy
import ctypes
import functools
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

from climbgen.codegen import config, pipeline, render  # noqa: E402
from climbgen.codegen.firmware_data import WARN_FLAGS  # noqa: E402

import fwbuild  # noqa: E402  (tests/: the generated-tree cache)

#: ``--cpu-profile``: CPU seconds per test, file and worker (tests/cpu_profile.py); pytester
#: for its test (tests/test_cpu_profile.py)
pytest_plugins = ("cpu_profile", "pytester")

STRICT = list(WARN_FLAGS)   # the one warning set (codegen/firmware_data.py)
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
_OWN_CACHE: list[str] = []
#: The modules that take longest (CPU seconds per file of ``make test-profile``, most first).
#: Under pytest-xdist (``make test``: ``--dist loadfile --no-loadscope-reorder``) they are handed
#: out first, so that no worker is still busy with a long module when the other has run dry.
#: It orders, never selects: a module missing here only starts later.
LONGEST_FIRST = ("test_pil.py", "test_fuzz.py", "test_identify.py", "test_batch.py",
                 "test_static_analysis.py", "test_ports.py", "test_tune.py", "test_trajectory.py",
                 "test_static_check_on.py", "test_fuzz_check_on.py", "test_arduino.py",
                 "test_identify_firmware.py", "test_emulate.py", "test_experiment.py",
                 "test_longrun.py", "test_cli_progress.py")


def pytest_configure(config: pytest.Config) -> None:
    """One firmware build cache for the session (and the CLIs it starts), not the user's, and
    one derivation per distinct design."""
    if "CLIMBGEN_CACHE_DIR" not in os.environ:
        import tempfile

        _OWN_CACHE.append(tempfile.mkdtemp(prefix="climbgen-test-cache-"))
        os.environ["CLIMBGEN_CACHE_DIR"] = _OWN_CACHE[0]
    _derive_once()


def _derive_once() -> None:
    """``pipeline.build`` once per distinct design (RobotSpec values) for the whole session,
    for the tests and the in-process CLI calls alike; every call gets its own deep copy (the
    CLI adds keys).  Deterministic derivation is still checked across processes: the golden
    firmware/ against a fresh generation, the CLI subprocess tests."""
    real = pipeline.build
    if getattr(real, "__wrapped__", None) is not None:
        return
    derived: dict[config.RobotSpec, dict[str, Any]] = {}

    @functools.wraps(real)
    def build(spec: config.RobotSpec) -> dict[str, Any]:
        if spec not in derived:
            derived[spec] = real(spec)
        return copy.deepcopy(derived[spec])
    pipeline.build = build  # type: ignore[assignment]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """In a pytest-xdist worker: the modules of :data:`LONGEST_FIRST` first, in that order,
    then the others in file order (a stable sort: every worker collects the same order, and
    the tests of a module keep theirs).  A run without workers keeps pytest's file order."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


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


def need_target(name: str):  # -> climbgen.sim.pil.targets.Target
    """A target of the cross-run harness, if its toolchain is installed: skip without it
    locally, fail in CI."""
    from climbgen.sim.pil import targets

    t = targets.TARGETS[name]
    for tool in t.tools:
        need_tool(tool)
    missing = t.missing()
    if missing:
        if IN_CI:
            pytest.fail(f"{name}: {missing} required in CI")
        pytest.skip(f"{name}: missing {missing}")
    return t


def need_libfuzzer(tree: Path, work: Path, harness: str) -> Path:
    """A libFuzzer target of sim/fuzz (``harness``: "tick" or "encoder") built on ``tree``;
    skip when clang or its libFuzzer runtime (libclang-rt) is missing locally, fail in CI.
    Without -g: the same instrumented code, a third less to compile (fzbuild._flags)."""
    from climbgen.sim.fuzz import build as fzbuild

    need_tool("clang")
    try:
        return fzbuild.build_fuzzer(tree, work, harness, debug=False)
    except RuntimeError as exc:          # clang without libclang-rt (libFuzzer runtime)
        if IN_CI:
            raise
        pytest.skip(f"cannot build a libFuzzer target: {str(exc)[-300:]}")


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``climbgen ARGS`` in this process (``climbgen.cli.main``, the console script's function):
    the exit status and what it printed, as a subprocess would report them, without paying
    for a new interpreter and its imports on every call."""
    from climbgen.cli import main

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
def build_cache() -> Path:
    """The session's firmware build cache ($CLIMBGEN_CACHE_DIR, see pytest_configure): every
    design is derived, rendered and built once for the whole suite."""
    from climbgen.sim import buildcache

    return buildcache.default_dir()


CosimRun = Callable[..., tuple[Any, dict]]


@pytest.fixture(scope="session")
def cosim_run(build_cache: Path) -> CosimRun:
    """``cosim.run`` of the paper robot, once per (scenario, feedforward, encoder) per session:
    tests that check different numbers of the same run share it.  The trace and metrics are
    shared, so tests only read them."""
    from dataclasses import replace

    from climbgen.sim import cosim

    spec = config.paper_robot()
    runs: dict[tuple[str, bool], tuple[Any, dict]] = {}

    def run(scenario: Any, feedforward: bool | None = None,
            encoder: str | None = None) -> tuple[Any, dict]:
        sc = scenario if encoder is None else replace(scenario, encoder=encoder)
        ff = sc.feedforward if feedforward is None else feedforward
        key = (repr(sc), ff)
        if key not in runs:
            runs[key] = cosim.run(sc, spec, build_cache, feedforward=ff)
        return runs[key]
    return run


@pytest.fixture(scope="session")
def paper_data(paper_spec: config.RobotSpec) -> dict:
    return pipeline.build(paper_spec)


@pytest.fixture(scope="session")
def paper_run(cosim_run: CosimRun) -> Callable[..., tuple[Any, dict]]:
    """``paper_run(name, feedforward=None)``: (trace, metrics) of ``climbgen.sim.cosim.run`` of the
    built-in scenario ``name`` (``scenarios.BUILTIN`` or ``FAULT_BUILTIN``) on the paper robot,
    run once per session whichever test asks first (the runs are deterministic): the
    :func:`cosim_run` of that scenario, so both share every run."""
    from climbgen.sim import scenarios

    def run(name: str, feedforward: bool | None = None) -> tuple[Any, dict]:
        return cosim_run({**scenarios.BUILTIN, **scenarios.FAULT_BUILTIN}[name], feedforward)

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


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The paper robot's generated tree and its design data (fwbuild's session-wide cache).
    A module that needs another tree, or a tool check first, defines its own ``tree``."""
    return fwbuild.cached_tree(tmp_path_factory)
