"""The output-directory contract of climbgen.codegen.output (README "Where the outputs go").

The directory the user named is never replaced (same inode, mode, owner), symlinks are written
through, the user's files are never touched (same inode, bytes and mode), each generated file is
replaced atomically, stale generated files are removed, and a failure (a full disk, a read-only
directory, a SIGKILL at any moment) leaves every file either fully old or fully new.
"""

from __future__ import annotations

import errno
import os
import random
import shutil
import signal
import stat
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from climbgen.codegen import config, output, pipeline, render
from climbgen.cli import main

STALE = "ports/host/README.md"       # in tree A only: stale when B is written


@pytest.fixture(scope="module")
def trees() -> tuple[dict[str, str], dict[str, str]]:
    """Two generated trees: A (pole -50) and B (pole -40, without STALE)."""
    spec = config.paper_robot()
    a = render.render(pipeline.build(spec))
    b = render.render(pipeline.build(config.override(spec, pole=-40.0)))
    b.pop(STALE)
    assert all(a[k] != b[k] for k in b if k.endswith(".c") and "gpi" in k)
    return a, b


def _user_files(out: Path) -> dict[str, tuple[int, int, bytes]]:
    """Create the user's own files in ``out``; return {rel: (inode, mode, bytes)}."""
    files = {"notes.txt": b"mine\n", "ports/host/my_board.c": b"int board;\n",
             "data/big.bin": os.urandom(1 << 20)}
    for rel, data in files.items():
        p = out / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    (out / "notes.txt").chmod(0o400)
    return _stat(out, files)


def _stat(out: Path, rels) -> dict[str, tuple[int, int, bytes]]:
    return {rel: ((out / rel).stat().st_ino, (out / rel).stat().st_mode,
                  (out / rel).read_bytes()) for rel in rels}


def _tree_is(out: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        assert (out / rel).read_text(encoding="utf-8") == text, rel


def _leftovers(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if p.name.endswith(output.TMP_SUFFIX)]


def test_directory_and_user_files_kept(trees, tmp_path: Path) -> None:
    """a/../a into a private (0700) directory holding the user's files: same inode and mode,
    the user's files untouched (not copied: same inode), stale generated files removed."""
    a, b = trees
    out = tmp_path / "fw5"
    out.mkdir(mode=0o700)
    out.chmod(0o700)
    user = _user_files(out)
    ino = out.stat().st_ino
    named = tmp_path / "fw5" / ".." / "fw5"
    output.write_tree(named, a)
    _tree_is(out, a)
    stale_dir = out / "ports" / "old"
    stale_dir.mkdir()
    (stale_dir / "old.c").write_text(a["gpi_controller.c"])    # a generated file of an old run
    (out / "ports" / "avr" / "README.md").chmod(0o444)         # a read-only generated file
    output.write_tree(named, b)
    _tree_is(out, b)
    assert not (out / STALE).exists() and not stale_dir.exists()
    assert (out / "ports" / "host").is_dir()                   # it still holds the user's file
    assert stat.S_IMODE((out / "ports" / "avr" / "README.md").stat().st_mode) == 0o444
    assert out.stat().st_ino == ino and stat.S_IMODE(out.stat().st_mode) == 0o700
    assert _stat(out, user) == user
    assert not _leftovers(out)


def test_cli_dot_dot_keeps_the_directory(trees, tmp_path: Path, capsys) -> None:
    out = tmp_path / "fw5"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    ino = out.stat().st_ino
    assert main(["--out", str(tmp_path / "fw5" / ".." / "fw5")]) == 0
    # climbgen's files are counted, not the user's
    assert f"wrote {len(trees[0])} files" in capsys.readouterr().out
    assert out.stat().st_ino == ino and (out / "notes.txt").read_text() == "mine"


def test_symlink_is_written_through(trees, tmp_path: Path) -> None:
    a, _ = trees
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to("real")
    output.write_tree(link, a)
    assert link.is_symlink() and os.readlink(link) == "real"
    _tree_is(real, a)
    dangling = tmp_path / "dangling"
    dangling.symlink_to("gone")
    with pytest.raises(output.OutputError, match="symlink to gone, which does not exist"):
        output.write_tree(dangling, a)
    assert not (tmp_path / "gone").exists()


def test_leftovers_of_a_killed_run_are_removed(trees, tmp_path: Path) -> None:
    a, _ = trees
    out = tmp_path / "fw"
    output.write_tree(out, a)
    left = out / (".Makefile.x1y2" + output.TMP_SUFFIX)
    left.write_text("half")
    output.write_tree(out, a)
    assert not left.exists() and not _leftovers(out)


def test_injected_full_disk_changes_nothing(trees, tmp_path: Path, monkeypatch) -> None:
    """ENOSPC while staging the 30th file: every file stays old, no temporary file remains."""
    a, b = trees
    out = tmp_path / "fw"
    output.write_tree(out, a)
    user = _user_files(out)
    real_stage = output._Commit.stage
    count = {"n": 0}

    def stage(self, target: Path, data: bytes) -> None:
        count["n"] += 1
        if count["n"] == 30:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_stage(self, target, data)

    monkeypatch.setattr(output._Commit, "stage", stage)
    with pytest.raises(output.OutputError, match="No space left on device.*nothing was changed"):
        output.write_tree(out, b)
    _tree_is(out, a)
    assert _stat(out, user) == user and not _leftovers(out)


@pytest.fixture
def tmpfs(tmp_path: Path):
    """A 2 MB tmpfs (root with mount rights only; else the test is skipped: the injected ENOSPC
    above covers the same path)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root or no mount rights)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_full_disk_changes_nothing(trees, tmpfs: Path, capsys) -> None:
    """A real full disk: the rest of a 2 MB tmpfs filled by the user's file."""
    a, _ = trees
    out = tmpfs / "fw"
    output.write_tree(out, a)
    filler = out / "filler.bin"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        while os.write(fd, b"\0" * 4096):
            pass
    except OSError as exc:
        assert exc.errno == errno.ENOSPC
    finally:
        os.close(fd)
    user = _stat(out, ["filler.bin"])
    assert main(["--pole", "-40", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "--out" in err[0], err
    _tree_is(out, a)
    assert _stat(out, ["filler.bin"]) == user and not _leftovers(out)


def test_read_only_directory(trees, tmpfs: Path) -> None:
    """A directory that cannot be written (a read-only mount: root ignores permission bits)."""
    a, b = trees
    out = tmpfs / "fw"
    output.write_tree(out, a)
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    with pytest.raises(output.OutputError, match="not writable"):
        output.write_tree(out, b)
    _tree_is(out, a)


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permission bits (see the tmpfs test)")
def test_read_only_directory_by_mode(trees, tmp_path: Path) -> None:
    a, b = trees
    out = tmp_path / "fw"
    output.write_tree(out, a)
    out.chmod(0o555)
    try:
        with pytest.raises(output.OutputError, match="not writable"):
            output.write_tree(out, b)
        _tree_is(out, a)
    finally:
        out.chmod(0o755)


def test_write_files_keeps_mode_and_is_all_or_nothing(tmp_path: Path) -> None:
    first = tmp_path / "robot.toml"
    first.write_text("old")
    first.chmod(0o600)
    (tmp_path / "fit.png").mkdir()
    with pytest.raises(output.OutputError, match="--plot .*fit.png: is a directory"):
        output.write_files({first: "new", tmp_path / "fit.png": b"png"},
                           {first: "--out", tmp_path / "fit.png": "--plot"})
    assert first.read_text() == "old"
    output.write_files({first: "new", tmp_path / "sub dir" / "é.png": b"png"})
    assert first.read_text() == "new" and stat.S_IMODE(first.stat().st_mode) == 0o600
    assert (tmp_path / "sub dir" / "é.png").read_bytes() == b"png"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.png", "robot.toml", "sub dir"]
    link = tmp_path / "link.toml"
    link.symlink_to("robot.toml")
    output.write_files({link: "through"})
    assert link.is_symlink() and first.read_text() == "through"


KILLS = 50


@pytest.fixture
def fast_dir(tmp_path: Path):
    """A directory on a RAM file system when there is one (/dev/shm: fsync costs nothing there,
    which keeps KILLS runs short; a kill's outcome does not depend on fsync, which guards
    against power loss), else under tmp_path."""
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        d = Path(tempfile.mkdtemp(prefix="climbgen-kill-", dir=shm))
        try:
            yield d
        finally:
            shutil.rmtree(d, ignore_errors=True)
    else:
        yield tmp_path


@pytest.mark.slow  # subprocesses killed at random points (make test runs it; make test-fast does not)
def test_sigkill_at_random_points(trees, fast_dir: Path) -> None:
    """SIGKILL a writing process KILLS times at random moments: after each kill every generated
    file is entirely the old or the new version (never missing, never half-written), the user's
    files and the directory are untouched; the next complete run leaves exactly the new tree."""
    a, b = trees
    out = fast_dir / "fw"
    output.write_tree(out, a)
    user = _user_files(out)
    ino, mode = out.stat().st_ino, out.stat().st_mode
    t0 = time.perf_counter()
    output.write_tree(out, b)
    duration = time.perf_counter() - t0
    rng = random.Random(16)
    interrupted = 0
    for i in range(KILLS):
        files = a if i % 2 else b
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: write, as climbgen does, until killed
            os.close(r)
            os.write(w, b"go")
            try:
                output.write_tree(out, files)
            finally:
                os._exit(0)
        os.close(w)
        os.read(r, 2)
        os.close(r)
        time.sleep(rng.uniform(0.0, duration))
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        killed = os.WIFSIGNALED(status)
        mixed = False
        for rel in a:
            p = out / rel
            if rel not in b:
                assert not p.exists() or p.read_text(encoding="utf-8") == a[rel], rel
                continue
            assert p.is_file(), f"kill {i}: {rel} missing"
            text = p.read_text(encoding="utf-8")
            assert text in (a[rel], b[rel]), f"kill {i}: {rel} is neither version"
            mixed |= text != files[rel]
        interrupted += killed and (mixed or bool(_leftovers(out)))
        assert _stat(out, user) == user
        assert (out.stat().st_ino, out.stat().st_mode) == (ino, mode)
    assert interrupted >= KILLS // 5, f"only {interrupted} kills hit a write in progress"
    output.write_tree(out, b)
    _tree_is(out, b)
    assert not (out / STALE).exists() and not _leftovers(out)
    assert _stat(out, user) == user


def _scenario(path: Path, name: str) -> str:
    path.write_text(f'name = "{name}"\nduration_s = 0.15\n[[moves]]\ntarget_rad = 0.1\n'
                    'duration_s = 0.1\n', encoding="utf-8")
    return str(path)


def _no_firmware(*args, **kwargs):
    raise AssertionError("the synthetic run builds no firmware")


def _fake_run(spec: config.RobotSpec):
    """(trace, metrics) of 100 ticks standing still, the shapes cosim.run returns."""
    from climbgen.sim.metrics import metrics
    from climbgen.sim.trace import AxisTrace, Trace

    trace = Trace(t_s=[k * spec.ts_s for k in range(100)],
                  axes={a.name: AxisTrace() for a in spec.axes})
    for ax in trace.axes.values():
        for key in ("desired_rad", "reference_rad", "angle_rad", "u", "targets_rad"):
            getattr(ax, key).extend([0.0] * 100)
        for key in ("counts", "desired_q4", "cmd_q14", "fault", "enc_errors"):
            getattr(ax, key).extend([0] * 100)
        ax.bridge.extend([(0, 0, 0, 1)] * 100)
    return trace, metrics(trace, {a.name: 1e-3 for a in spec.axes})


def test_interrupted_sim_lists_only_what_it_wrote(tmp_path: Path, monkeypatch, capsys) -> None:
    """Ctrl-C during the second scenario: metrics.json (written after each scenario's plot and
    trace) lists the earlier run's scenario and the first one, whose files are all there."""
    import json

    from climbgen.sim import cosim

    out = tmp_path / "res"
    out.mkdir()
    (out / "metrics.json").write_text('{"scenarios": {"old": {"axes": {}}}}\n')
    calls = {"n": 0}

    def run(scenario, spec, *args, **kwargs):  # a short synthetic run: only the writing matters
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return _fake_run(spec)

    monkeypatch.setattr(cosim, "run", run)
    monkeypatch.setattr(cosim, "firmware_for", _no_firmware)
    first, second = _scenario(tmp_path / "a.toml", "first"), _scenario(tmp_path / "b.toml",
                                                                       "second")
    assert main(["sim", "--scenario", first, "--scenario", second, "--out", str(out)]) == 130
    assert capsys.readouterr().err.strip() == "climbgen: interrupted"
    listed = json.loads((out / "metrics.json").read_text())["scenarios"]
    assert sorted(listed) == ["first", "old"]
    assert (out / "first.png").stat().st_size > 1000 and (out / "first.csv").is_file()
    assert not (out / "second.png").exists() and not (out / "second.csv").exists()
    assert not _leftovers(out)


def test_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    """A UTF-8 BOM (as Windows editors write it) in robot.toml and a scenario file."""
    from climbgen.sim import scenarios

    cfg = tmp_path / "robot.toml"
    cfg.write_bytes(b"\xef\xbb\xbfpole = -45\n[axes.left]\nA = 159\nB = 11\n"
                    b"counts_per_rev = 1200\n")
    assert config.load(cfg).axes[0].pole == -45.0
    sc = tmp_path / "s.toml"
    sc.write_bytes(b"\xef\xbb\xbf" + Path(_scenario(tmp_path / "x.toml", "bom")).read_bytes())
    assert scenarios.load(str(sc)).name == "bom"


def test_sim_never_overwrites_a_users_file_with_an_output_name(tmp_path: Path, monkeypatch,
                                                                capsys) -> None:
    """A first.csv of the user's (no metrics.json lists it): exit 1 naming it, bytes kept; a
    run interrupted between announcing and finishing a scenario is recognised on a re-run."""
    import json

    from climbgen.sim import cosim

    out = tmp_path / "res"
    out.mkdir()
    (out / "first.csv").write_text("my own data\n")
    monkeypatch.setattr(cosim, "run", lambda scenario, spec, *a, **k: _fake_run(spec))
    monkeypatch.setattr(cosim, "firmware_for", _no_firmware)
    first = _scenario(tmp_path / "a.toml", "first")
    assert main(["sim", "--scenario", first, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "first.csv exists and is not climbgen's" in err and err.count("\n") == 1
    assert (out / "first.csv").read_text() == "my own data\n"
    assert not (out / "first.png").exists() and not (out / "metrics.json").exists()

    (out / "first.csv").unlink()
    (out / "first.png").write_bytes(b"half-written by a killed run")   # announced, not listed
    (out / "metrics.json").write_text('{"scenarios": {}, "writing": ["first"]}\n')
    assert main(["sim", "--scenario", first, "--out", str(out)]) == 0
    data = json.loads((out / "metrics.json").read_text())
    assert sorted(data["scenarios"]) == ["first"] and "writing" not in data
    assert (out / "first.png").stat().st_size > 1000
