"""The two caches behind a fast cold generation (compiled templates, the sympy derivation's
results) change no byte of the output, and a warm cache really spares the sympy import."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from climbgen.codegen import symbolic_cache

pytestmark = pytest.mark.slow  # new interpreters

RUN = ("import sys; from climbgen import cli; code = cli.main(['--pole', '-50', '--out', sys.argv[1]]);"
       " print('sympy' in sys.modules); sys.exit(code)")


def _generate(out: Path, cache: str) -> bool:
    """Generate the paper's design in a new process; True if it imported sympy."""
    env = {**os.environ, "CLIMBGEN_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-c", RUN, str(out)], env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()[-1] == "True"


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_cached_generation_is_byte_identical_and_skips_sympy(tmp_path: Path) -> None:
    blocker = tmp_path / "not a directory"   # an unusable cache only costs time
    blocker.write_text("")
    assert _generate(tmp_path / "uncached", str(blocker)) is True
    cache = tmp_path / "cache dir"
    assert _generate(tmp_path / "cold", str(cache)) is True   # empty cache: derives, stores
    assert _generate(tmp_path / "warm", str(cache)) is False
    assert list(cache.glob("symbolic-*.json")) and list(cache.glob("jinja-*/*.cache"))
    uncached = _tree(tmp_path / "uncached")
    assert "gpi_controller.c" in uncached
    assert uncached == _tree(tmp_path / "cold") == _tree(tmp_path / "warm")


def test_number_keys_keep_type_and_every_bit() -> None:
    assert symbolic_cache.number_key(260, 13, -50) != symbolic_cache.number_key(260.0, 13, -50)
    assert symbolic_cache.number_key(float.fromhex("0x1.0000000000001p+0"), 1, 1) != \
        symbolic_cache.number_key(1.0, 1, 1)
    assert symbolic_cache.number_key("1", 1, 1) is None
