"""A non-editable install works from another directory: the templates ship with the package."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from conftest import ROOT


def test_non_editable_install_runs_elsewhere(tmp_path: Path) -> None:
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                        "--no-build-isolation", "--target", str(target), str(ROOT)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert list(target.glob("codegen/templates/*.j2")), "templates missing from the install"
    for doc in ("identify.md", "errata.md"):  # --help and README point to them
        assert (target / "codegen" / "docs" / doc).is_file(), f"docs/{doc} missing"
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(target)
    r = subprocess.run([sys.executable, "-c", "import sys; from codegen.cli import main; "
                        "sys.exit(main(['--pole', '-50', '--out', 'fw']))"],
                       cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (work / "fw" / "gpi_controller.c").is_file()
    import codegen
    assert not Path(codegen.__file__).is_relative_to(target)
