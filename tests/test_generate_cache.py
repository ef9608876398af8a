"""The two caches behind a fast cold generation (compiled templates, the sympy derivation's
results) change no byte of the output, and a warm cache really spares the sympy import."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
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


#: one writer process: say it is ready, wait for the start signal, put N_PUTS keys of its own
WRITER = ("import os, sys, time; from climbgen.codegen import symbolic_cache as c\n"
          "go, name = sys.argv[1], sys.argv[2]\n"
          "open(go + '.' + name, 'w').close()\n"
          "while not os.path.exists(go): time.sleep(0.001)\n"
          "for i in range(int(sys.argv[3])): c.put('race', f'{name}-{i}', float(i))\n")
N_WRITERS = 4
N_PUTS = 40


def test_concurrent_puts_keep_every_entry(tmp_path: Path) -> None:
    """Four processes merging into the one cache file at once lose none of each other's keys
    (without put's lock, read-merge-replace races drop entries)."""
    cache = tmp_path / "cache dir"
    go = tmp_path / "go"
    env = {**os.environ, "CLIMBGEN_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(go), f"w{n}", str(N_PUTS)],
                              env=env, stderr=subprocess.PIPE, text=True)
             for n in range(N_WRITERS)]
    deadline = time.monotonic() + 60
    while not all((tmp_path / f"go.w{n}").exists() for n in range(N_WRITERS)) and \
            time.monotonic() < deadline and all(p.poll() is None for p in procs):
        time.sleep(0.005)
    go.write_text("")                  # all four start putting at the same moment
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    (path,) = cache.glob("symbolic-*.json")
    stored = set(json.loads(path.read_text(encoding="utf-8"))["race"])
    want = {f"w{n}-{i}" for n in range(N_WRITERS) for i in range(N_PUTS)}
    assert not want - stored, f"lost {len(want - stored)} of {len(want)} entries"
