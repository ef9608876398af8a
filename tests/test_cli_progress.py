"""Progress on a terminal and -q/-v/--json on every subcommand that prints a summary.

Progress (climbgen.codegen.progress) is drawn only on a terminal and never with -q or --json:
checked on a fake terminal in-process, and once for real on a pseudo-terminal.  Scenario names
complete on every --scenario option (_CLIMBGEN_COMPLETE, click's completion, in-process).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pty
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from climbgen import cli
from climbgen.codegen import progress
from climbgen.codegen.identify import logs

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "codegen" / "samples"


class Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def climbgen(*args: str, tty: bool = False) -> tuple[int, str, str]:
    """``climbgen ARGS`` in-process: status, stdout, stderr (stderr a terminal if ``tty``)."""
    out, err = io.StringIO(), (Terminal() if tty else io.StringIO())
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(list(args))
    return status, out.getvalue(), err.getvalue()


def test_progress_only_on_a_terminal_and_not_quiet() -> None:
    tty = Terminal()
    bar = progress.Progress(4, "job", "runs", tty)
    bar.note("reading")
    bar(2)
    bar(4)
    text = tty.getvalue()
    assert "\rjob: reading" in text and "2/4 runs" in text and text.endswith("\n")
    for stream, quiet in ((io.StringIO(), False), (Terminal(), True)):
        bar = progress.Progress(4, "job", "runs", stream, quiet=quiet)
        bar.note("x")
        bar(4)
        bar.close()
        assert stream.getvalue() == ""


def test_measure_shows_its_stages_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    from climbgen.sim import bench_sizes
    from climbgen.sim.pil import cost

    class Cycles:
        def markdown(self) -> str:
            return "# cycles\n"

    monkeypatch.setattr(bench_sizes, "measure", lambda tree: {})
    monkeypatch.setattr(bench_sizes, "markdown", lambda sizes, standalone: "# sizes\n")
    monkeypatch.setattr(cost, "collect", lambda tree, work: Cycles())
    err = Terminal()
    with contextlib.redirect_stderr(err):
        got = cli.measure({"a.c": "int x;\n"}, quiet=False)
    assert got["sizes_markdown"].startswith("### sizes")
    assert "--measure: building every module" in err.getvalue() and "2/2 steps" in err.getvalue()
    err = Terminal()
    with contextlib.redirect_stderr(err):
        cli.measure({"a.c": "int x;\n"}, quiet=True)
    assert err.getvalue() == ""


def test_experiment_json_quiet(tmp_path: Path) -> None:
    cfg = str(SAMPLES / "true_robot.toml")
    status, out, err = climbgen("experiment", "--config", cfg, "--kind", "steps", "--out",
                                str(tmp_path / "s.csv"), "--json")
    assert status == 0, err
    doc = json.loads(out)
    assert doc["kind"] == "steps" and doc["rows"] > 1000 and doc["out"] == str(tmp_path / "s.csv")
    status, out, err = climbgen("-q", "experiment", "--config", cfg, "--kind", "steps",
                                "--out", str(tmp_path / "s2.csv"))
    assert (status, out, err) == (0, "", "")
    assert (tmp_path / "s2.csv").read_bytes() == (tmp_path / "s.csv").read_bytes()


def test_robust_bar_on_a_terminal_and_json(tmp_path: Path) -> None:
    args = ("robust", "--scenario", "case1-bezier", "--samples", "2", "--chunk", "2",
            "--workers", "1")
    status, out, err = climbgen(*args, "--out", str(tmp_path / "a"), tty=True)
    assert status == 0, err
    assert "robust: [" in err and "2/2 robots" in err and "wrote" in out
    status, out, err = climbgen(*args, "--out", str(tmp_path / "b"), "--json", tty=True)
    assert status == 0 and err == "", err
    doc = json.loads(out)
    assert doc["samples"] == 2 and sorted(doc["axes"]) == ["left", "right"] and doc["wall_s"] > 0
    stored = json.loads((tmp_path / "b" / "robust.json").read_text())
    assert doc["axes"] == stored["axes"]


def _fake_tune(monkeypatch: pytest.MonkeyPatch) -> None:
    """tune.tune without the co-simulations: 3 runs, progress after each."""
    from climbgen.sim import tune

    def fake(spec: Any, scenario: Any, lim: Any, workdir: Path, workers: Any = None,
             progress: Any = None) -> Any:
        points = [tune.Point(axis=a.name, pole=p, max_abs_error_rad=0.01, max_abs_u=0.5,
                             u_noise_rms=0.01, u_noise_analytic=0.01, phase_margin_deg=50.0,
                             modulus_margin=0.6, robust_a=(0.5, 2.0), warnings=())
                  for p in (-30.0, -60.0, -90.0) for a in spec.axes]
        for k in range(1, 4):
            progress(k)
        chosen = {a.name: -90.0 for a in spec.axes}
        return tune.Result(points=points, chosen=chosen, final=points[-2:], runs=3)

    monkeypatch.setattr(tune, "tune", fake)


def test_tune_bar_json_quiet_verbose(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_tune(monkeypatch)
    args = ("tune", "--scenario", "case3")
    status, out, err = climbgen(*args, "--out", str(tmp_path / "a"), "-v", tty=True)
    assert status == 0, err
    assert "tune: [" in err and "3/" in err and "chosen poles" in out
    assert str(tmp_path / "a" / "tune.json") in out                  # -v: the files written
    status, out, err = climbgen(*args, "--out", str(tmp_path / "b"), "--json", tty=True)
    assert status == 0 and err == "", err
    doc = json.loads(out)
    assert doc["chosen"] == {"left": -90.0, "right": -90.0} and doc["runs"] == 3
    assert (0, "", "") == climbgen("-q", *args, "--out", str(tmp_path / "c"), tty=True)


def test_emulate_json_quiet(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The summary of emulate (its metrics.json) without the emulation itself (test_emulate)."""
    from climbgen.sim.emulate import main as emulate_main

    def fake(scenarios: Any, spec: Any, out: Path, no_ff: bool, boot: bool) -> Any:
        out.mkdir(parents=True, exist_ok=True)
        doc = {"scenarios": {sc.name: {"metrics": {"left": {"ticks": 7}}} for sc in scenarios}}
        (out / "metrics.json").write_text(json.dumps(doc))
        yield "a table"

    monkeypatch.setattr(emulate_main, "emulate", fake)
    status, out, err = climbgen("emulate", "--scenario", "case2", "--out", str(tmp_path), "--json")
    assert status == 0, err
    assert json.loads(out)["scenarios"] == {"case2": {"metrics": {"left": {"ticks": 7}}}}
    assert climbgen("-q", "emulate", "--scenario", "case2", "--out", str(tmp_path)) == (0, "", "")
    assert climbgen("emulate", "--scenario", "case2", "--out", str(tmp_path))[1] == "a table\n"


RAMP = str(SAMPLES / "ramp.csv")      # a ramp log alone: static friction, no fit (fast)


def test_identify_quiet_and_progress_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(logs, "PROGRESS_BYTES", 1000)       # the sample counts as large
    status, out, err = climbgen("identify", RAMP)
    assert status == 0 and err == "" and "static friction" in out   # no terminal: no progress
    status, out, err = climbgen("identify", RAMP, tty=True)
    assert status == 0 and "\rclimbgen identify: reading" in err and err.endswith("\n"), err
    assert climbgen("-q", "identify", RAMP, tty=True) == (0, "", "")     # -q before it
    assert climbgen("identify", RAMP, "--quiet", tty=True) == (0, "", "")


def test_progress_on_a_real_pty() -> None:
    """The progress as a user sees it: stderr a pseudo-terminal, in a child process."""
    master, slave = pty.openpty()
    code = ("import sys; from climbgen.codegen.identify import logs; logs.PROGRESS_BYTES = 1000; "
            "from climbgen.cli import main; sys.exit(main(sys.argv[1:]))")
    try:
        proc = subprocess.run([sys.executable, "-c", code, "identify", RAMP],
                              stdout=subprocess.PIPE, stderr=slave, cwd=ROOT, timeout=120,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
        os.set_blocking(master, False)
        seen = b""
        with contextlib.suppress(BlockingIOError):
            while chunk := os.read(master, 65536):
                seen += chunk
    finally:
        os.close(slave)
        os.close(master)
    assert proc.returncode == 0 and b"static friction" in proc.stdout
    assert b"climbgen identify: reading" in seen and b"100 %" in seen, seen


@pytest.mark.parametrize("command", ["sim", "emulate", "robust", "tune"])
def test_scenario_names_complete_on_every_scenario_option(command: str) -> None:
    from click.shell_completion import ShellComplete

    comp = ShellComplete(cli.cli, {}, "climbgen", "_CLIMBGEN_COMPLETE")
    got = [c.value for c in comp.get_completions([command, "--scenario"], "case1")]
    assert got == ["case1-bezier", "case1-step"], command
    files = comp.get_completions([command, "--scenario"], "my_scen")
    assert [(c.value, c.type) for c in files] == [("my_scen", "file")]


@pytest.mark.parametrize("command", ["experiment", "tune", "robust", "emulate", "identify"])
def test_subcommands_document_quiet_verbose_json(command: str) -> None:
    status, out, _ = climbgen(command, "--help")
    assert status == 0
    for flag in ("-q, --quiet", "-v, --verbose", "--json"):
        assert flag in out, (command, flag)
