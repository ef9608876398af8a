"""``pytest --cpu-profile``: CPU seconds per test, per file and per pytest-xdist worker.

Wall times of a shared machine depend on its load; CPU seconds do not, so the suite's budget
(``make test`` within 4 minutes on 2 cores, README "Tests") is kept in CPU seconds.  For each test
this plugin records, around its whole protocol (setup, call, teardown: a fixture is charged to the
first test that builds it), the process's own CPU (``resource.getrusage(RUSAGE_SELF)``, user +
system) and that of its children that finished meanwhile (``RUSAGE_CHILDREN``: compilers,
emulators, analysers, CLI subprocesses), and the wall time.  Each worker also reports its whole
process (imports and collection included) and its wall time from start to end, so the balance
between workers shows.

At the end it prints the 30 most expensive tests and files and the totals; ``--cpu-profile-out
FILE`` also writes every record as JSON.  ``make test-profile`` runs the suite with both
(``build/test-profile.json``).  Without ``--cpu-profile`` the plugin does nothing.
"""

from __future__ import annotations

import json
import resource
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterator

import pytest

TOP = 30
_KEY = "cpu_profile"


def _cpu() -> tuple[float, float]:
    """(own, children) CPU seconds, user + system, of this process so far."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("cpu-profile")
    group.addoption("--cpu-profile", action="store_true", default=False,
                    help="print CPU seconds (own + child processes) per test, file and worker")
    group.addoption("--cpu-profile-out", metavar="FILE", default=None,
                    help="with --cpu-profile: also write every record to FILE as JSON")


class Recorder:
    """Per-test records of one process (a worker, or the only process without workers)."""

    def __init__(self, worker: str) -> None:
        self.worker = worker
        self.tests: list[dict[str, Any]] = []
        self.start_wall = time.monotonic()

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item: pytest.Item) -> Iterator[None]:
        own0, kids0 = _cpu()
        wall0 = time.monotonic()
        yield
        own1, kids1 = _cpu()
        self.tests.append({"nodeid": item.nodeid, "file": item.path.name, "worker": self.worker,
                           "own_s": own1 - own0, "children_s": kids1 - kids0,
                           "wall_s": time.monotonic() - wall0})

    def summary(self) -> dict[str, Any]:
        own, kids = _cpu()
        return {"worker": self.worker, "tests": self.tests, "process_own_s": own,
                "process_children_s": kids, "wall_s": time.monotonic() - self.start_wall,
                "end_time": time.time()}


class Controller:
    """Collects the workers' summaries (``workeroutput``) and prints the tables."""

    def __init__(self, config: pytest.Config, local: Recorder | None) -> None:
        self.config = config
        self.local = local
        self.workers: list[dict[str, Any]] = []
        self.start_wall = time.monotonic()
        self.start_time = time.time()

    @pytest.hookimpl(optionalhook=True)      # a pytest-xdist hook: absent without it
    def pytest_testnodedown(self, node: Any, error: Any) -> None:
        out = getattr(node, "workeroutput", {}).get(_KEY)
        if out is not None:
            self.workers.append(json.loads(out))

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        workers = list(self.workers)
        if self.local is not None:
            workers.append(self.local.summary())
        if not workers:
            return
        report = build_report(workers, time.monotonic() - self.start_wall, self.start_time)
        for line in format_report(report):
            terminalreporter.write_line(line)
        out = self.config.getoption("cpu_profile_out")
        if out:
            path = Path(out)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps({**report, "workers": workers}, indent=1) + "\n")
            terminalreporter.write_line(f"cpu profile: {path}")


def build_report(workers: list[dict[str, Any]], wall_s: float,
                 start_time: float) -> dict[str, Any]:
    """Totals per test, per file and per worker (seconds) of the workers' summaries; a worker's
    ``done_s`` is when it finished, in seconds from the start of the session (``start_time``,
    ``time.time()``)."""
    tests = [t for w in workers for t in w["tests"]]
    files: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for t in tests:
        f = files[t["file"]]
        f["own_s"] += t["own_s"]
        f["children_s"] += t["children_s"]
        f["wall_s"] += t["wall_s"]
        f["tests"] += 1
    per_worker = [{"worker": w["worker"], "tests": len(w["tests"]),
                   "tests_cpu_s": sum(t["own_s"] + t["children_s"] for t in w["tests"]),
                   "process_cpu_s": w["process_own_s"] + w["process_children_s"],
                   "wall_s": w["wall_s"], "done_s": w["end_time"] - start_time}
                  for w in workers]
    return {
        "wall_s": wall_s,
        "tests_cpu_s": sum(t["own_s"] + t["children_s"] for t in tests),
        "process_cpu_s": sum(w["process_cpu_s"] for w in per_worker),
        "per_worker": sorted(per_worker, key=lambda w: w["worker"]),
        "top_tests": sorted(tests, key=lambda t: -(t["own_s"] + t["children_s"]))[:TOP],
        "top_files": sorted(({"file": k, **v} for k, v in files.items()),
                            key=lambda f: -(f["own_s"] + f["children_s"]))[:TOP],
    }


def _short(nodeid: str, width: int = 100) -> str:
    """A node id on one line, at most ``width`` characters."""
    text = nodeid.encode("unicode_escape").decode("ascii")
    return text if len(text) <= width else text[:width - 3] + "..."


def format_report(r: dict[str, Any]) -> list[str]:
    """The report as terminal lines: the top tests and files, the workers, the totals."""
    lines = ["", f"===== cpu profile: top {TOP} tests (CPU s = own + children) ====="]
    for t in r["top_tests"]:
        lines.append(f"{t['own_s'] + t['children_s']:7.2f} = {t['own_s']:6.2f} + "
                     f"{t['children_s']:6.2f}  wall {t['wall_s']:6.2f}  {t['worker']:>6}  "
                     f"{_short(t['nodeid'])}")
    lines.append(f"===== cpu profile: top {TOP} files =====")
    for f in r["top_files"]:
        lines.append(f"{f['own_s'] + f['children_s']:7.2f} = {f['own_s']:6.2f} + "
                     f"{f['children_s']:6.2f}  wall {f['wall_s']:6.2f}  "
                     f"{int(f['tests']):4d} tests  {f['file']}")
    lines.append("===== cpu profile: workers =====")
    for w in r["per_worker"]:
        lines.append(f"{w['worker']:>6}: {w['tests']:4d} tests, tests {w['tests_cpu_s']:7.1f} s CPU,"
                     f" process {w['process_cpu_s']:7.1f} s CPU, done at {w['done_s']:6.1f} s")
    lines.append(f"total: tests {r['tests_cpu_s']:.1f} s CPU, processes {r['process_cpu_s']:.1f} s "
                 f"CPU (imports and collection included), wall {r['wall_s']:.1f} s")
    return lines


def pytest_configure(config: pytest.Config) -> None:
    if not config.getoption("cpu_profile"):
        return
    workerinput = getattr(config, "workerinput", None)      # set in a pytest-xdist worker
    if workerinput is not None:
        rec = Recorder(str(workerinput.get("workerid", "worker")))
        config.pluginmanager.register(rec, "cpu_profile_recorder")
        config.stash[_STASH] = rec
        return
    local = None
    if not getattr(config.option, "numprocesses", None):   # no pytest-xdist workers
        local = Recorder("main")
        config.pluginmanager.register(local, "cpu_profile_recorder")
    config.pluginmanager.register(Controller(config, local), "cpu_profile_controller")


_STASH = pytest.StashKey[Recorder]()


def pytest_sessionfinish(session: pytest.Session) -> None:
    rec = session.config.stash.get(_STASH, None)
    workeroutput = getattr(session.config, "workeroutput", None)
    if rec is not None and workeroutput is not None:
        workeroutput[_KEY] = json.dumps(rec.summary())
