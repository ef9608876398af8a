"""The layers of docs/architecture.md, checked on the source: every import of every module of
the application (climbgen/), the generator (codegen/) and the simulator and targets (sim/),
function-local and TYPE_CHECKING imports included, points down, and the modules import each
other without a cycle (so no function-local import can be hiding one).

Module names are resolved through the packages themselves (their ``__name__`` and folder), so
the test reads the same under any import names.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

from climbgen import codegen
from climbgen import sim

import climbgen
from conftest import ROOT

#: Folder -> layer rank: a module may import only modules of its own or a lower rank.
LAYERS = {"climbgen": 2, "sim": 1, "codegen": 0}
PACKAGES = {pkg.__name__: Path(pkg.__file__).resolve().parent for pkg in (codegen, sim, climbgen)}


def _module_names() -> dict[str, Path]:
    """Every module of the three packages: dotted name -> file."""
    found = {}
    for name, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([name, *parts])] = path
    return found


MODULES = _module_names()


def _segment(lines: list[bytes], node: ast.stmt) -> str:
    """The source text of ``node`` (what ``ast.get_source_segment`` returns, from lines split
    once: that function splits the whole file again on every call, and this walk makes ~500)."""
    first, last = node.lineno - 1, (node.end_lineno or node.lineno) - 1
    end = node.end_col_offset if node.end_col_offset is not None else len(lines[last])
    if first == last:
        return lines[first][node.col_offset:end].decode("utf-8")
    return b"".join([lines[first][node.col_offset:], *lines[first + 1:last],
                     lines[last][:end]]).decode("utf-8")


def _imports(name: str, path: Path) -> list[tuple[str, int, str]]:
    """(imported project module, line, source text) of every import in ``path``."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    source = path.read_text(encoding="utf-8")
    lines = source.encode("utf-8").splitlines(keepends=True)
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                       for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in MODULES:          # `import codegen.model.x` -> the module
                t = t.rpartition(".")[0]
            if t:
                out.append((t, node.lineno, _segment(lines, node)))
    return out


def _layer(module: str) -> str:
    return MODULES[module].resolve().relative_to(ROOT.resolve()).parts[0]


@functools.cache
def _graph() -> dict[str, list[tuple[str, int, str]]]:
    """Module -> its imports (read when a test asks, not when the file is collected: every
    pytest-xdist worker collects it)."""
    return {m: _imports(m, p) for m, p in MODULES.items()}


def test_the_layers_are_the_documented_folders() -> None:
    assert {_layer(m) for m in MODULES} == set(LAYERS)
    assert len([m for m in MODULES if _layer(m) == "climbgen"]) >= 5   # the CLI's modules


def test_every_import_points_down() -> None:
    """The generator imports nothing of the simulator or the CLI; the simulator nothing of the
    CLI (it may use the generator)."""
    upward = [f"{MODULES[m].relative_to(ROOT)}:{line}: {text}"
              for m, edges in _graph().items() for t, line, text in edges
              if LAYERS[_layer(t)] > LAYERS[_layer(m)]]
    assert not upward, "imports that point up a layer:\n" + "\n".join(upward)


def test_no_import_cycles() -> None:
    """Tarjan's strongly connected components of the module graph (local imports included)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in {t for t, _, _ in _graph()[v]} - {v}:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(_graph()):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_cli_is_one_click_application() -> None:
    """click only in the application layer; no argparse main and no ``__main__`` block left
    below it (each tool is a ``climbgen`` subcommand)."""
    for m, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                 for a in n.names}
        names |= {(n.module or "").split(".")[0] for n in ast.walk(tree)
                  if isinstance(n, ast.ImportFrom) and not n.level}
        assert "argparse" not in names, f"{path}: argparse (make it a climbgen subcommand)"
        if _layer(m) != "climbgen":
            assert "click" not in names, f"{path}: click below the application layer"
            assert "__main__" not in path.read_text(encoding="utf-8"), f"{path}: a main block"


def test_the_detector_catches_an_upward_import(tmp_path: Path) -> None:
    """The walk sees a function-local import (the form the old CLI used to hide its cycle)."""
    gen = next(m for m in MODULES if _layer(m) == "codegen" and m.count(".") >= 1)
    up = next(m for m in MODULES if _layer(m) == "sim" and m.count(".") >= 1)
    probe = tmp_path / "probe.py"
    probe.write_text(f"def f():\n    import {up}\n")
    assert [t for t, _, _ in _imports(gen, probe)] == [up]
