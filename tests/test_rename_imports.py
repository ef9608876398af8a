"""tools/rename_imports.py: what it rewrites from the old import names (``codegen``, ``sim``) and
what it leaves alone, that a second run changes nothing, and that the tree has no old name left
(a branch merged without re-running it fails here)."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

_spec = importlib.util.spec_from_file_location("rename_imports", ROOT / "tools" / "rename_imports.py")
assert _spec is not None and _spec.loader is not None
rename = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rename)
PATTERN = rename.ref_pattern(rename.known_modules(ROOT))

OLD_PY = '''"""Uses codegen.output and sim.pil.targets (docs: codegen/docs/identify.md)."""
import codegen
import sim.cosim  # noqa: F401
import codegen.model as m
from codegen import cli, config
from codegen.identify.command import identify
from sim.pil import (cost,
                     targets)
from . import local
from climbgen.codegen import render


def f(monkeypatch, sim_dir):
    monkeypatch.setattr("codegen.output.write_files", None)
    run(["sim", "--scenario", "case2"])           # a subcommand, not a module
    cmd = [sys.executable, "-m", "codegen.cli", "--help"]
    path = sim_dir / "sim.png"
    return codegen.render.template_dir(), resources.files("codegen.templates")
'''

NEW_PY = '''"""Uses climbgen.codegen.output and climbgen.sim.pil.targets (docs: climbgen/docs/identify.md)."""
from climbgen import codegen
import climbgen.sim.cosim  # noqa: F401
import climbgen.codegen.model as m
from climbgen import cli
from climbgen.codegen import config
from climbgen.identify import identify
from climbgen.sim.pil import (cost,
                              targets)
from . import local
from climbgen.codegen import render


def f(monkeypatch, sim_dir):
    monkeypatch.setattr("climbgen.codegen.output.write_files", None)
    run(["sim", "--scenario", "case2"])           # a subcommand, not a module
    cmd = [sys.executable, "-m", "climbgen.cli", "--help"]
    path = sim_dir / "sim.png"
    return codegen.render.template_dir(), resources.files("climbgen.templates")
'''


def test_python_imports_strings_and_names() -> None:
    got = rename.rewrite_python(OLD_PY, PATTERN, Path("x.py"))
    assert got == NEW_PY
    assert rename.rewrite_python(got, PATTERN, Path("x.py")) == got      # idempotent


def test_pyproject_names_not_folders() -> None:
    old = ('packages = ["codegen", "codegen.templates", "sim", "sim.pil"]\n'
           '[tool.setuptools.package-dir]\n"codegen" = "codegen"\n"codegen.templates" = '
           '"templates"\n"sim.pil" = "sim/pil"\n[project.scripts]\nclimbgen = "codegen.cli:main"\n'
           '[tool.setuptools.package-data]\n"sim.pil.support" = ["*.c"]\n')
    got = rename.rewrite_pyproject(rename.rewrite_text(old, PATTERN))
    assert got == ('packages = ["climbgen.codegen", "climbgen.templates", "climbgen.sim", '
                   '"climbgen.sim.pil"]\n'
                   '[tool.setuptools.package-dir]\n"climbgen.codegen" = "codegen"\n'
                   '"climbgen.templates" = "templates"\n"climbgen.sim.pil" = "sim/pil"\n'
                   '[project.scripts]\nclimbgen = "climbgen.cli:main"\n'
                   '[tool.setuptools.package-data]\n"climbgen.sim.pil.support" = ["*.c"]\n')
    assert rename.rewrite_pyproject(rename.rewrite_text(got, PATTERN)) == got


def test_markdown_commands_and_references() -> None:
    old = ("Run `python -m sim.pil.cost --report DIR`; the model is "
           "`codegen.models.gpi.GpiModel`, the file\ncodegen/models/gpi.py, the plot sim.png.\n")
    got = rename.reflow(old, rename.rewrite_text(old, PATTERN))
    assert got == ("Run `climbgen cost --report DIR`; the model is "
                   "`climbgen.codegen.models.gpi.GpiModel`, the file\n"
                   "codegen/models/gpi.py, the plot sim.png.\n")


def test_the_tree_has_no_old_import_name() -> None:
    """``--check`` over every file git knows: nothing left to rename."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "rename_imports.py"), "--check",
                        str(ROOT)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, "run python3 tools/rename_imports.py:\n" + r.stdout
