"""``pytest --cpu-profile`` (tests/cpu_profile.py, ``make test-profile``): a test whose child
process burns CPU is charged with it, per test, per file and per pytest-xdist worker."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import cpu_profile

BURN = """
import subprocess, sys

def test_child_burns():
    subprocess.run([sys.executable, "-c", "sum(i * i for i in range(2_000_000))"], check=True)

def test_idle():
    pass
"""


def _run(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch, *args: str) -> dict:
    monkeypatch.setenv("PYTHONPATH", str(Path(cpu_profile.__file__).parent))
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")    # only what the run needs
    for name in ("PYTEST_ADDOPTS", "PYTEST_XDIST_WORKER", "PYTEST_XDIST_TESTRUNUID",
                 "PYTEST_XDIST_WORKER_COUNT"):                 # not this session's
        monkeypatch.delenv(name, raising=False)
    pytester.makeconftest('pytest_plugins = ("cpu_profile",)\n')
    pytester.makepyfile(test_burn=BURN, test_other="def test_other():\n    pass\n")
    out = pytester.path / "profile.json"
    res = pytester.runpytest_subprocess("--cpu-profile", "--cpu-profile-out", str(out), *args)
    res.assert_outcomes(passed=3)
    res.stdout.fnmatch_lines(["*cpu profile: top 30 tests*", "*cpu profile: workers*",
                              "total: tests * s CPU, processes * s CPU*"])
    return json.loads(out.read_text())


@pytest.mark.slow  # two pytest subprocesses, one with two workers
@pytest.mark.parametrize("args, workers", [((), {"main"}),
                                           (("-p", "xdist.plugin", "-n", "2"), {"gw0", "gw1"})])
def test_the_child_process_cpu_is_charged_to_its_test(pytester: pytest.Pytester,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      args: tuple[str, ...],
                                                      workers: set[str]) -> None:
    report = _run(pytester, monkeypatch, *args)
    top = report["top_tests"][0]
    assert top["nodeid"] == "test_burn.py::test_child_burns"
    assert top["children_s"] > 0.05 and top["children_s"] > 5 * top["own_s"]
    idle = next(t for t in report["top_tests"] if t["nodeid"].endswith("test_idle"))
    assert idle["children_s"] < 0.02
    files = {f["file"]: f for f in report["top_files"]}
    assert files["test_burn.py"]["tests"] == 2 and files["test_other.py"]["tests"] == 1
    assert {w["worker"] for w in report["per_worker"]} == workers
    assert sum(w["tests"] for w in report["per_worker"]) == 3
    assert report["tests_cpu_s"] == pytest.approx(
        sum(w["tests_cpu_s"] for w in report["per_worker"]))
    assert report["process_cpu_s"] >= report["tests_cpu_s"]


def test_report_totals_and_order() -> None:
    def rec(nodeid: str, own: float, kids: float) -> dict:
        return {"nodeid": nodeid, "file": nodeid.split("::")[0], "worker": "gw0",
                "own_s": own, "children_s": kids, "wall_s": own + kids}
    workers = [{"worker": "gw1", "tests": [rec("b.py::y", 1.0, 0.0)], "process_own_s": 2.0,
                "process_children_s": 0.5, "wall_s": 3.0, "end_time": 110.0},
               {"worker": "gw0", "tests": [rec("a.py::x", 0.5, 2.0), rec("a.py::z", 0.0, 0.25)],
                "process_own_s": 1.0, "process_children_s": 2.5, "wall_s": 4.0,
                "end_time": 104.0}]
    r = cpu_profile.build_report(workers, 12.0, 100.0)
    assert [t["nodeid"] for t in r["top_tests"]] == ["a.py::x", "b.py::y", "a.py::z"]
    assert [f["file"] for f in r["top_files"]] == ["a.py", "b.py"]
    assert r["tests_cpu_s"] == pytest.approx(3.75) and r["process_cpu_s"] == pytest.approx(6.0)
    assert [(w["worker"], w["done_s"]) for w in r["per_worker"]] == [("gw0", 4.0), ("gw1", 10.0)]
    lines = cpu_profile.format_report(r)
    assert any(line.startswith("total: tests 3.8 s CPU, processes 6.0 s CPU") for line in lines)
