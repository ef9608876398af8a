"""A non-editable install works from another directory: the templates ship with the package,
installing prints no warning (setuptools warns about package data it would not ship), and the
install holds one top-level import name, ``climbgen`` (docs/architecture.md, "Import names")."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

pytestmark = pytest.mark.slow  # pip install


def _warnings(output: str) -> list[str]:
    """The lines of pip's output that warn, except pip's notes on this machine's index
    configuration (a configured index location that does not exist), which are not the project's."""
    return [line for line in output.splitlines()
            if "warn" in line.lower() and not ("Location '" in line and "is ignored" in line)]


def _clean_copy(dest: Path) -> Path:
    """The files git knows (tracked and new) in ``dest``: a clone without build/, whose stale
    build/lib of an older layout setuptools would otherwise put into the wheel."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                             "--exclude-standard"], cwd=ROOT, capture_output=True, check=True)
    for rel in sorted(set(listed.stdout.decode().split("\0")) - {""}):
        if (ROOT / rel).is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, dest / rel)
    return dest


def test_non_editable_install_runs_elsewhere(tmp_path: Path) -> None:
    target = tmp_path / "site"
    src = _clean_copy(tmp_path / "src")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                        "--no-build-isolation", "--target", str(target), str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert not _warnings(r.stdout + r.stderr), r.stdout + r.stderr

    def installed(package: str) -> Path:
        """Where the install put an import name (package data included)."""
        return target.joinpath(*package.split("."))

    assert list(installed("climbgen.templates").glob("*.j2")), "templates missing from the install"
    for port in ("host", "cortex-m", "avr", "avr/examples/climbgen_move"):
        assert list(installed("climbgen.templates").glob(f"ports/{port}/*.j2")), \
            f"ports/{port} missing"
    assert list(installed("climbgen.sim.pil.support").glob("*.c")), "PIL support files missing"
    assert list(installed("climbgen.sim.fuzz").glob("fz_*.c")), "fuzz drivers missing"
    for doc in ("identify.md", "errata.md"):  # --help and README point to them
        assert (installed("climbgen.docs") / doc).is_file(), f"docs/{doc} missing"
    assert (installed("climbgen") / "cli.py").is_file()
    top = sorted(p.name for p in target.iterdir() if not p.name.endswith(".dist-info")
                 and p.name not in ("bin", "__pycache__"))
    assert top == ["climbgen"], f"top-level import names of the install: {top}"
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(target)
    r = subprocess.run([sys.executable, "-c", "import sys; from climbgen.cli import main; "
                        "sys.exit(main(['--pole', '-50', '--out', 'fw']))"],
                       cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (work / "fw" / "gpi_controller.c").is_file()
    from climbgen import codegen
    assert not Path(codegen.__file__).is_relative_to(target)
