"""Batch co-simulation: the vectorized plant against the scalar one, N robots against
``climbgen sim``, the build cache, and campaigns (``climbgen robust``, local and on Dask)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from climbgen.codegen import config, pipeline, render
from climbgen.cli import main
from climbgen.sim import batch, buildcache, params, robust, scenarios
from climbgen.sim.plant import BridgeInput, Plant
from climbgen.sim.vecplant import VecPlant

from conftest import IN_CI, ROOT, CosimRun

pytestmark = pytest.mark.slow  # batch co-simulations and campaigns


@pytest.fixture(scope="module")
def cache(build_cache: Path) -> Path:
    return build_cache


@pytest.fixture(scope="module")
def case3(cosim_run: CosimRun) -> tuple:
    return cosim_run(scenarios.BUILTIN["case3"])


def _plant(A: tuple[float, float], B: tuple[float, float], friction: float, payload: float,
           incl: float, disturbances: bool = True) -> Plant:
    base = params.RobotParams()
    axes = {n: params.for_reduced_model(a, b, base, static_duty=0.06 * friction,
                                        coulomb_duty=params.PAPER_COULOMB_DUTY * friction)
            for n, a, b in zip(("left", "right"), A, B)}
    robot = replace(base, inclination=math.radians(incl), mass=base.mass + payload)
    return Plant(axes, robot, ts=1e-3, disturbances=disturbances)


MIX = [((159, 260), (11, 13), 1.0, 0.0, 90.0, True),
       ((130, 300), (8, 16), 0.5, 1.0, 60.0, True),
       ((190, 210), (14, 9.5), 1.5, 0.3, 75.0, True),
       ((159, 260), (11, 13), 1.0, 0.0, 90.0, False),       # no friction: reversals
       ((170, 240), (10, 12), 1.2, 0.8, 0.0, True)]         # horizontal floor: no gravity


#: Steps of the vectorized-vs-scalar comparison: case 3 up to 0.4 s after the load is put on
#: (at step 5000).  Every line-to-line arc of sim/plant.py and sim/vecplant.py that the whole
#: 7.8 s run executes is executed by step 5000 (measured with a sys.settrace line tracer); the
#: rest of case 3 (the last down move under the load, the final hold) repeats paths compared.
VEC_STEPS = 5400


def test_vectorized_plant_matches_scalar_plant_over_case3(case3: tuple) -> None:
    """The case-3 bridge inputs (plus coast and brake stretches, a locked wheel and a load)
    into scalar and vectorized plants of five different robots, VEC_STEPS steps: equal to
    1e-9 rad."""
    trace, _ = case3
    names = list(trace.axes)
    pins = np.array([trace.axes[n].bridge for n in names], dtype=np.int64)   # (axes, T, 4)
    T = VEC_STEPS
    assert pins.shape[1] > T
    pins[0, 2000:2300, 3] = 0                      # left coasts (enable low)
    pins[1, 4000:4200, 1:3] = 0                    # right brakes (IN1 = IN2)
    scalar = [_plant(*c) for c in MIX]
    vec = VecPlant([_plant(*c) for c in MIX])
    worst = 0.0
    for k in range(T):
        if k == 3000:                              # robot 2, left wheel blocked for 0.3 s
            scalar[2].set_locked("left", True)
            vec.set_locked(np.arange(vec.size) == 4, True)
        if k == 3300:
            scalar[2].set_locked("left", False)
            vec.set_locked(np.arange(vec.size) == 4, False)
        if k == 5000:                              # robot 1, right wheel: a heavy load
            scalar[1].set_external_torque("right", -0.3)
            vec.set_external_torque(np.arange(vec.size) == 3, -0.3)
        drive = {n: BridgeInput(pins[i, k, 0] / 799, bool(pins[i, k, 1]), bool(pins[i, k, 2]),
                                bool(pins[i, k, 3])) for i, n in enumerate(names)}
        for p in scalar:
            p.step(drive)
        flat = np.tile(pins[:, k, :], (len(MIX), 1))
        vec.step(*vec.drive(flat[:, 0], flat[:, 1], flat[:, 2], flat[:, 3], 799))
        ref = np.array([p.angle(n) for p in scalar for n in names])
        worst = max(worst, float(np.max(np.abs(ref - vec.theta))))
    assert worst <= 1e-9
    assert vec.slow_elements > 0                   # the substepped stick/slip path ran
    counts = np.array([p.counts(n) for p in scalar for n in names])
    assert np.array_equal(vec.counts(), counts)


def test_identical_robots_give_identical_traces_equal_to_climbgen_sim(case3: tuple,
                                                                      cache: Path) -> None:
    trace, m = case3
    n = 8
    bm, bt = batch.run([scenarios.BUILTIN["case3"]] * n, config.paper_robot(), cache,
                       record=True)
    arr = bt.arrays()
    for a, name in enumerate(trace.axes):
        s = trace.axes[name].arrays()
        for key in ("counts", "cmd_q14", "desired_q4", "fault", "u"):
            assert np.array_equal(arr[key][:, :, a], np.repeat(s[key][:, None], n, 1)), key
        assert np.array_equal(arr["bridge"][:, :, a], np.repeat(s["bridge"][:, None], n, 1))
        assert np.max(np.abs(arr["angle_rad"][:, :, a] - s["angle_rad"][:, None])) <= 1e-12
        assert np.max(np.abs(arr["desired_rad"][:, :, a] - s["desired_rad"][:, None])) <= 1e-12
    for r in range(n):
        got = batch.metrics_of(bm, r, list(trace.axes))
        for name in trace.axes:
            for key in got[name]:                  # every metric the batch accumulates
                want = m[name][key]
                if isinstance(want, float):
                    assert got[name][key] == pytest.approx(want, rel=1e-12, abs=1e-15), key
                else:
                    assert got[name][key] == want, key


@pytest.mark.parametrize("name", ["fault-stall", "fault-encoder-reversed"])
def test_batch_fault_injection_equals_climbgen_sim(name: str, cache: Path,
                                                   cosim_run: CosimRun) -> None:
    sc = scenarios.FAULT_BUILTIN[name]
    _, m = cosim_run(sc)
    bm, _ = batch.run([sc] * 3, config.paper_robot(), cache)
    for r in range(3):
        got = batch.metrics_of(bm, r, ["left", "right"])
        for axis in ("left", "right"):
            for key in ("fault_code", "fault_detected_s", "max_abs_error_rad", "max_abs_u"):
                assert got[axis][key] == m[axis][key], (axis, key)


def test_build_cache_builds_each_tree_once_under_concurrency(tmp_path: Path) -> None:
    files = render.render(pipeline.build(config.paper_robot()))
    libs: list[Path] = []
    threads = [threading.Thread(target=lambda: libs.append(buildcache.host_library(files,
                                                                                   tmp_path)))
               for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(libs)) == 1 and libs[0].exists()
    entries = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert [p.name for p in entries] == [buildcache.key(files)]      # no leftover temp dirs
    other = dict(files)
    other["climbgen.c"] += "\n/* changed */\n"
    assert buildcache.key(other) != buildcache.key(files)


SHORT = """name = "short"
duration_s = 0.5
[[moves]]
target_rad = 0.5
duration_s = 0.4
"""


def _robust_args(tmp_path: Path, out: str, *extra: str) -> list[str]:
    f = tmp_path / "short.toml"
    f.write_text(SHORT)
    return ["robust", "--scenario", str(f), "--samples", "8", "--seed", "7", "--chunk", "3",
            "--spread", "A=20%,B=30%,friction=50%,payload=0..1kg,inclination=60..90",
            "--out", str(tmp_path / out), *extra]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The campaign of :func:`_robust_args` in this process, one worker, one chunk of 8, into
    ``b`` of the directory returned: the replay test compares it with a 2-worker subprocess run
    in chunks of 3, the rerun test starts from a copy of it.  Only read, never written."""
    base = tmp_path_factory.mktemp("campaign")
    assert main(_robust_args(base, "b", "--workers", "1", "--chunk", "8")) == 0
    return base


def test_robust_campaign_is_deterministic_and_replayable(campaign: Path, tmp_path: Path) -> None:
    base = campaign
    r1 = subprocess.run([sys.executable, "-m", "climbgen",
                         *_robust_args(base, "a", "--workers", "2")],
                        capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r1.returncode == 0, r1.stderr
    assert r1.stderr == ""                          # no progress bar without a terminal
    a = (base / "a" / "robust.json").read_text()
    b = (base / "b" / "robust.json").read_text().replace(str(base / "b"), str(base / "a"))
    assert a == b
    doc = json.loads(a)
    assert doc["samples"] == 8
    for axis in ("left", "right"):
        st = doc["axes"][axis]
        for key in robust.STAT_METRICS:
            s = st[key]
            assert s["p50"] <= s["p95"] <= s["p99"] <= s["max"]
        assert st["fault_trips"] == 0
    for key in robust.STAT_METRICS:
        assert (base / "a" / f"hist_{key}.png").stat().st_size > 5000
    rows = (base / "a" / "robots.csv").read_text().splitlines()
    assert len(rows) == 9
    assert "max_abs_error_rad" in r1.stdout and "worst robot" in r1.stdout
    # the worst robot, replayed alone by climbgen sim, has the campaign's numbers
    w = doc["axes"]["left"]["worst"][0]
    rep = tmp_path / "replay"
    assert main(["sim", "--scenario", str(base / "a" / w["scenario_file"]),
                 "--out", str(rep)]) == 0
    m = json.loads((rep / "metrics.json").read_text())["axes"]["left"]
    assert m["max_abs_error_rad"] == w["metrics"]["max_abs_error_rad"]
    assert m["max_abs_u"] == w["metrics"]["max_abs_u"]


def test_robust_rerun_removes_the_earlier_worst_robots(campaign: Path, tmp_path: Path) -> None:
    """A second, smaller campaign into the same --out: worst/ holds exactly the replay
    files its robust.json lists; a file of the user's there is kept.  The first campaign is
    the shared 8-robot one (the same output whatever the workers and chunks: the replay test)."""
    shutil.copytree(campaign / "b", tmp_path / "c")
    (tmp_path / "c" / "worst" / "notes.toml").write_text("# mine\n")
    args = _robust_args(tmp_path, "c", "--workers", "1")
    args[args.index("--samples") + 1] = "2"          # robots 0 and 1 only: fewer worst files
    assert main(args) == 0
    doc = json.loads((tmp_path / "c" / "robust.json").read_text())
    listed = {w["scenario_file"] for ax in doc["axes"].values() for w in ax["worst"]}
    present = {f"worst/{p.name}" for p in (tmp_path / "c" / "worst").iterdir()}
    assert present == listed | {"worst/notes.toml"}


@pytest.mark.parametrize("spread,needle", [
    ("A=20", "relative spread"), ("A=120%", "P < 100"), ("payload=2..1kg", "LO <= HI"),
    ("mass=3%", "KEY one of"), ("inclination=50..100", "<= 90"), ("A=10%,A=20%", "twice"),
    ("A=20%,,B=3%", "empty item"), ("B=99%", "no physical plant"),
])
def test_bad_spread_is_one_line(spread: str, needle: str, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code = main(["robust", "--scenario", "case2", "--samples", "2", "--spread", spread,
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("climbgen: error: --spread") and needle in err
    assert not out.exists()


def test_same_robots_on_a_dask_cluster(tmp_path: Path) -> None:
    """Chunks on a LocalCluster over TCP on loopback: exactly the local results."""
    if IN_CI:
        import distributed  # noqa: F401  (CI installs it: make setup, the [test] extra)
    distributed = pytest.importorskip("distributed")
    sc = scenarios.from_mapping({"name": "short", "duration_s": 0.3, "moves": [
        {"target_rad": 0.3, "duration_s": 0.25}]}, "test", "short")
    spec = config.paper_robot()
    sp = robust.parse_spread("A=20%,B=30%,friction=50%,payload=0..1kg")
    tasks = robust.chunks(4, 2, spread=sp, spec=spec, plant_spec=None, scenario=sc, seed=5,
                          feedforward=True)
    local = robust.execute(tasks, 1, None)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = robust.execute(tasks, 1, cluster.scheduler_address)
    for key in local:
        assert np.array_equal(local[key], remote[key], equal_nan=True), key


def test_robust_counts_fault_trips_of_injected_faults(tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text('[[faults]]\nkind = "stall"\naxis = "left"\nat_s = 0.1\n')
    args = _robust_args(tmp_path, "f", "--workers", "1", "--faults", str(faults))
    args[args.index("--samples") + 1] = "3"
    assert main(args) == 0
    doc = json.loads((tmp_path / "f" / "robust.json").read_text())
    assert doc["axes"]["left"]["fault_trips"] == 3
    # the model-based check sees a locked wheel within a few ticks, before the 0.2 s STALL
    # window (docs/faults.md, fault-stall: PLAUSIBILITY)
    assert doc["axes"]["left"]["fault_trips_by_kind"] == {"PLAUSIBILITY": 3}
    assert doc["axes"]["right"]["fault_trips"] == 0
    assert doc["faults"][0]["kind"] == "stall"
    worst = doc["axes"]["left"]["worst"][0]
    assert 'kind = "stall"' in (tmp_path / "f" / worst["scenario_file"]).read_text()


def test_progress_bar_only_on_a_terminal() -> None:
    class Tty(list):
        def isatty(self) -> bool:
            return True

        def write(self, s: str) -> None:
            self.append(s)

        def flush(self) -> None:
            pass

    tty = Tty()
    bar = robust.Progress(10, tty)
    bar(5)
    bar(10)
    assert "5/10 robots" in tty[0] and tty[-1] == "\n"
    quiet = Tty()
    quiet.isatty = lambda: False          # type: ignore[method-assign]
    robust.Progress(10, quiet)(10)
    assert quiet == []
