#!/usr/bin/env python3
"""Move climbgen's import names under the one owned top-level package ``climbgen``.

    python3 tools/rename_imports.py [--check] [ROOT]

The folders stay (codegen/, sim/, templates/, docs/); their import names become:

    codegen            -> climbgen.codegen      (folder codegen/)
    codegen.cli        -> climbgen.cli          (the CLI moved to climbgen/ before the rename)
    codegen.identify.command -> climbgen.identify
    codegen.templates  -> climbgen.templates    (folder templates/, package data)
    codegen.docs       -> climbgen.docs         (folder docs/, package data)
    sim                -> climbgen.sim          (folder sim/)

and ``python -m sim.*`` / ``tests/fuzz/fzbuild.py`` command lines become the ``climbgen``
subcommands that replaced them.  Rewritten, in every file git tracks (firmware/, the golden
generated tree, excepted: ``make golden`` regenerates it):

* Python: import statements (absolute ones; relative imports need nothing), string literals
  (monkeypatch targets, ``importlib.resources`` names, ``-m`` arguments, docstrings) and
  comments.  Code is never touched: ``import codegen`` becomes ``from climbgen import codegen``,
  so the name ``codegen`` stays bound and ``codegen.render.x`` keeps working.
* pyproject.toml: the package names (keys), never the folders (values), and the entry point.
* Markdown, the Makefile, .ci/run, TOML, shell and Jinja files: dotted module references and
  command lines.

A dotted reference is rewritten only when its first component after ``codegen.`` / ``sim.``
is a real module or package of that folder (so ``sim.png`` or a subcommand name ``"sim"`` stay).
Idempotent: a name already under ``climbgen.`` is never matched again, so the lead can re-run
it after merging branches that still use the old names.  ``--check`` rewrites nothing and exits
1 if something would change (and lists the files).  Prints a warning for ``import codegen.x``
without ``as`` in a file that also uses the name in code (rewrite such a file by hand).
"""

from __future__ import annotations

import io
import re
import subprocess
import sys
import tokenize
from pathlib import Path

OLD = ("codegen", "sim")
#: Specific old dotted names first (longest match wins), then the packages.
SPECIAL = {
    "codegen.cli": "climbgen.cli",
    "codegen.identify.command": "climbgen.identify",
    "codegen.templates": "climbgen.templates",
    "codegen.docs": "climbgen.docs",
}
#: Command lines of the argparse mains the climbgen subcommands replaced (other branches may
#: still add them); applied before the module names.
COMMANDS = [
    ("python -m sim.pil.table_variant", "climbgen table-variant"),
    ("python -m sim.pil.cost", "climbgen cost"),
    ("python -m sim.pil", "climbgen pil"),
    ("python -m sim.bench_sizes", "climbgen sizes"),
    ("python -m sim.bench", "climbgen bench"),
    ("python -m sim.longrun", "climbgen longrun"),
    ("python -m sim.arduino", "climbgen arduino-build"),
    ("python -m sim.build_check", "climbgen build-check"),
    ("python -m codegen.cli", "python -m climbgen"),
    ('"-m", "codegen.cli"', '"-m", "climbgen"'),
    ("python tests/fuzz/fzbuild.py", "climbgen fuzz"),
    ("codegen/docs/", "climbgen/docs/"),          # where the installed package data lives
    ("codegen/templates/", "climbgen/templates/"),
    ("as codegen/docs beside", "as climbgen/docs beside"),
]
TEXT_SUFFIXES = {".md", ".toml", ".j2", ".sh", ".txt", ".cfg", ".ini", ".yml", ".yaml"}
TEXT_NAMES = {"Makefile", "run"}
SKIP_PREFIXES = ("firmware/", "tools/rename_imports.py", "tests/test_rename_imports.py")
WIDTH = 99

#: The source-tree mechanism: climbgen.codegen is ../codegen etc. without an install.
INIT_MARK = "# source tree:"
INIT_TREE = '''
# source tree: the generator (codegen/), the simulator (sim/) and the package data (templates/,
# docs/) are folders beside this one; an install maps them below climbgen/ (pyproject.toml
# package-dir).  In a checkout, the checkout's root joins this package's search path, so
# climbgen.codegen is ../codegen there too (docs/architecture.md, "Import names").
import os as _os

_here = _os.path.dirname(_os.path.abspath(__file__))
_root = _os.path.dirname(_here)
if not _os.path.isdir(_os.path.join(_here, "codegen")) and \\
        _os.path.isfile(_os.path.join(_root, "codegen", "pipeline.py")):
    __path__.append(_root)
del _os, _here, _root
'''


def known_modules(root: Path) -> dict[str, set[str]]:
    """Each old package's first-level names: its modules, subpackages and data packages."""
    found: dict[str, set[str]] = {}
    for pkg in OLD:
        names = {p.stem for p in (root / pkg).glob("*.py") if p.stem != "__init__"}
        names |= {p.name for p in (root / pkg).iterdir()
                  if p.is_dir() and (p / "__init__.py").is_file()}
        found[pkg] = names
    found["codegen"] |= {"templates", "docs", "cli", "identify"}
    found["sim"] |= {"fuzz"}
    return found


def new_name(dotted: str) -> str:
    """The new import name of an old dotted name (already new: unchanged)."""
    for old in sorted(SPECIAL, key=len, reverse=True):
        if dotted == old or dotted.startswith(old + "."):
            return SPECIAL[old] + dotted[len(old):]
    head = dotted.split(".")[0]
    return f"climbgen.{dotted}" if head in OLD else dotted


def ref_pattern(known: dict[str, set[str]]) -> re.Pattern[str]:
    """Dotted references ``codegen.<known>...`` / ``sim.<known>...`` not already qualified."""
    alts = "|".join(f"{pkg}\\.(?:{'|'.join(sorted(map(re.escape, names)))})\\b"
                    for pkg, names in known.items())
    return re.compile(rf"(?<![\w.])(?:{alts})(?:\.\w+)*")


def rewrite_text(text: str, pattern: re.Pattern[str]) -> str:
    for old, new in COMMANDS:
        text = text.replace(old, new)
    return pattern.sub(lambda m: new_name(m.group(0)), text)


_FROM = re.compile(r"^(?P<i>[ \t]*)from[ \t]+(?P<mod>(?:codegen|sim)(?:\.\w+)*)[ \t]+import\b"
                   r"(?P<rest>.*)$")
_IMPORT = re.compile(r"^(?P<i>[ \t]*)import[ \t]+(?P<names>(?:codegen|sim)\b[^#\n]*?)"
                     r"(?P<tail>[ \t]*(?:#.*)?)$")


def _from_line(m: re.Match[str]) -> str:
    """``from codegen[.x] import a, b`` with the names' own new homes (``cli`` moved)."""
    indent, mod, rest = m.group("i"), m.group("mod"), m.group("rest")
    names_part, _, comment = rest.partition("#")
    simple = re.fullmatch(r"\s*([\w]+(?:\s+as\s+\w+)?(?:\s*,\s*[\w]+(?:\s+as\s+\w+)?)*)\s*",
                          names_part)
    if simple is None:                           # parenthesized or star: only the module moves
        return f"{indent}from {new_name(mod)} import{rest}"
    groups: dict[str, list[str]] = {}
    for item in (s.strip() for s in simple.group(1).split(",")):
        name = item.split()[0]
        full = new_name(f"{mod}.{name}")
        base = new_name(mod)
        if not full.startswith(base + "."):      # the name itself moved (codegen.cli)
            base, _, leaf = full.rpartition(".")
            item = leaf + item[len(name):] if leaf != name else item
        groups.setdefault(base, []).append(item)
    tail = f"  #{comment}" if comment else ""
    lines = [wrap(f"{indent}from {base} import ", items) for base, items in groups.items()]
    return "\n".join(lines[:-1] + [lines[-1] + tail])


def fill(head: str, items: list[str], close: str, width: int = WIDTH) -> str:
    """``head`` + the comma-separated ``items`` + ``close``, continued under the first item
    when a line would be wider than ``width`` (the project's 100 columns)."""
    lines, line, pad = [], head, " " * len(head)
    for i, item in enumerate(items):
        piece = item + (close if i == len(items) - 1 else ",")
        if line != head and len(line) + len(piece) > width:
            lines.append(line.rstrip())
            line = pad
        line += piece + " "
    lines.append(line.rstrip())
    return "\n".join(lines)


def wrap(head: str, items: list[str]) -> str:
    """An import line, in parentheses over several lines if it would be too wide."""
    one = head + ", ".join(items)
    return one if len(one) <= WIDTH else fill(head + "(", items, ")")


def _import_line(m: re.Match[str], uses_name: set[str], path: Path) -> str:
    """``import codegen`` -> ``from climbgen import codegen``; ``import codegen.x as y`` ->
    ``import climbgen.codegen.x as y``."""
    indent, tail = m.group("i"), m.group("tail")
    out = []
    for item in (s.strip() for s in m.group("names").split(",")):
        parts = item.split()
        mod = parts[0]
        if mod.split(".")[0] not in OLD:
            out.append(f"{indent}import {item}")
        elif len(parts) == 3:                                        # import a.b as c
            out.append(f"{indent}import {new_name(mod)} as {parts[2]}")
        elif "." not in mod:                                         # import codegen
            target = new_name(mod)
            out.append(f"{indent}from {target.rpartition('.')[0]} import {mod}")
        else:                                                        # import codegen.x
            out.append(f"{indent}import {new_name(mod)}")
            if mod.split(".")[0] in uses_name:
                print(f"warning: {path}: `import {mod}` and the name "
                      f"{mod.split('.')[0]!r} is used in code; bind it by hand", file=sys.stderr)
    out[-1] += tail
    return "\n".join(out)


def rewrite_python(text: str, pattern: re.Pattern[str], path: Path) -> str:
    """Strings and comments through :func:`rewrite_text`, then the import statements."""
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, SyntaxError):
        print(f"warning: {path}: not tokenizable, left as it is", file=sys.stderr)
        return text
    lines = text.splitlines(keepends=True)
    offsets = [0]
    for line in lines:
        offsets.append(offsets[-1] + len(line))
    edits = []
    uses_name: set[str] = set()
    for i, tok in enumerate(tokens):
        if tok.type in (tokenize.STRING, tokenize.COMMENT):
            new = rewrite_text(tok.string, pattern)
            if new != tok.string and tok.string[:3] in ('"""', "'''"):   # a docstring: prose
                pad = " " * tok.start[1]
                new = reflow(pad + tok.string, pad + new)[len(pad):]
            if new != tok.string:
                start = offsets[tok.start[0] - 1] + tok.start[1]
                end = offsets[tok.end[0] - 1] + tok.end[1]
                edits.append((start, end, new))
        elif tok.type == tokenize.NAME and tok.string in OLD and i + 1 < len(tokens) \
                and tokens[i + 1].string == "." and not tok.line.lstrip().startswith(
                    ("import ", "from ")):
            uses_name.add(tok.string)
    for start, end, new in reversed(edits):
        text = text[:start] + new + text[end:]
    out = []
    shift = None                  # columns the names of an open ``from x import (`` moved by
    for line in text.splitlines(keepends=True):
        body, nl = (line[:-1], "\n") if line.endswith("\n") else (line, "")
        if shift is not None:     # a continuation line: keep it under the first name
            body = " " * shift + body if shift > 0 else body[min(-shift, len(body) -
                                                                 len(body.lstrip())):]
            shift = None if ")" in body else shift
            out.append(body + nl)
            continue
        m = _FROM.match(body)
        if m:
            new_body = _from_line(m)
            if "(" in body and ")" not in body:
                shift = new_body.index("(") - body.index("(")
            body = new_body
        else:
            m = _IMPORT.match(body)
            if m:
                body = _import_line(m, uses_name, path)
        out.append(body + nl)
    return "".join(out)


_TOML_KV = re.compile(r'^(?P<key>"[\w.]+")(?P<rest>\s*=.*)$')
_TOML_NAME = re.compile(r'"((?:codegen|sim)(?:\.\w+)*)"')
_ENTRY = re.compile(r'"((?:codegen|sim)(?:\.\w+)*):(\w+)"')


_PACKAGES = re.compile(r"^packages = \[(?P<items>[^\]]*)\]\n", re.M)


def rewrite_pyproject(text: str) -> str:
    """Package names (list items, table keys) and the entry point; the folders stay; the
    ``packages`` list reflowed to the project's width."""
    text = _rewrite_pyproject_names(text)

    def reflow(m: re.Match[str]) -> str:
        return fill("packages = [", [i.strip() for i in m.group("items").split(",")
                                     if i.strip()], "]") + "\n"
    return _PACKAGES.sub(reflow, text)


def _rewrite_pyproject_names(text: str) -> str:
    out = []
    for line in text.splitlines(keepends=True):
        line = _ENTRY.sub(lambda m: f'"{new_name(m.group(1))}:{m.group(2)}"', line)
        m = _TOML_KV.match(line.rstrip("\n"))
        if m:                                  # "name" = "folder" / "name" = [globs]
            key = _TOML_NAME.sub(lambda k: f'"{new_name(k.group(1))}"', m.group("key"))
            line = key + m.group("rest") + ("\n" if line.endswith("\n") else "")
        elif not line.lstrip().startswith("#"):
            line = _TOML_NAME.sub(lambda k: f'"{new_name(k.group(1))}"', line)
        out.append(line)
    return "".join(out)


def rewrite_init(text: str) -> str:
    return text if INIT_MARK in text else text.rstrip("\n") + "\n" + INIT_TREE


def tracked(root: Path) -> list[str]:
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                             "--exclude-standard"], cwd=root, capture_output=True, check=True)
    return sorted({f for f in listed.stdout.decode().split("\0") if f})


def rewrite_file(root: Path, rel: str, pattern: re.Pattern[str]) -> str | None:
    """The new text of ``rel``, or None if it is not a file this script rewrites."""
    path = root / rel
    if rel.startswith(SKIP_PREFIXES) or not path.is_file() or path.is_symlink():
        return None
    if not (path.suffix in TEXT_SUFFIXES or path.suffix == ".py" or path.name in TEXT_NAMES):
        return None
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return None
    if rel == "pyproject.toml":
        return rewrite_pyproject(rewrite_text(text, pattern))
    if path.suffix == ".py":
        new = rewrite_python(text, pattern, Path(rel))
        return rewrite_init(new) if rel == "climbgen/__init__.py" else new
    new = rewrite_text(text, pattern)
    return reflow(text, new) if path.suffix == ".md" else new


_NOT_PROSE = ("|", "```", "#", "- ", "* ", ">", "+", "$")
_BULLETS = ("- ", "* ")


def _split_at(line: str, width: int) -> int:
    """The last space at or before ``width`` outside a backtick code span (0: none)."""
    best, ticks = 0, 0
    indent = len(line) - len(line.lstrip())
    for i, ch in enumerate(line):
        if ch == "`":
            ticks += 1
        elif ch == " " and ticks % 2 == 0 and indent < i <= width:
            best = i
    return best


def _prose(line: str) -> bool:
    """A line that continues a paragraph (not a new bullet, row, heading or closing quote)."""
    stripped = line.strip()
    return bool(stripped) and not stripped.startswith(_NOT_PROSE) and \
        stripped not in ('"""', "'''") and not re.match(r"\d+\. ", stripped)


def _splittable(line: str) -> bool:
    """A paragraph's or a bullet's line (a table row or heading is never broken)."""
    return _prose(line) or line.strip().startswith(_BULLETS)


def reflow(old: str, new: str, width: int = WIDTH + 1) -> str:
    """``new`` (``old`` with longer names, line for line) with every line that the rename
    pushed past ``width`` columns broken at a space, its tail carried into the next line of
    the same paragraph (then that one, as far as needed) or onto a line of its own.  Lines
    that were long before, tables, code blocks and headings stay as they are."""
    olds, news = old.split("\n"), new.split("\n")
    if len(olds) != len(news):
        return new
    out: list[str] = []
    carry, carry_indent, fence = "", "", False
    for before, line in zip(olds, news):
        if line.lstrip().startswith("```"):
            fence = not fence
        if carry:
            if _prose(line) and not fence:
                indent = line[:len(line) - len(line.lstrip())]
                line = indent + carry + " " + line.lstrip()
            else:
                out.append(carry_indent + carry)
            carry = ""
        if len(line) > width and len(before) <= width and not fence and _splittable(line):
            cut = _split_at(line, width)
            if cut:
                carry_indent = line[:len(line) - len(line.lstrip())]
                if line.strip().startswith(_BULLETS):
                    carry_indent += "  "
                line, carry = line[:cut].rstrip(), line[cut + 1:].strip()
        out.append(line)
    if carry:
        out.append(carry_indent + carry)
    return "\n".join(out)


def main(argv: list[str]) -> int:
    check = "--check" in argv
    args = [a for a in argv if a != "--check"]
    root = Path(args[0] if args else Path(__file__).resolve().parent.parent).resolve()
    pattern = ref_pattern(known_modules(root))
    changed = []
    for rel in tracked(root):
        new = rewrite_file(root, rel, pattern)
        if new is None or new == (root / rel).read_text(encoding="utf-8"):
            continue
        changed.append(rel)
        if not check:
            (root / rel).write_text(new, encoding="utf-8")
    for rel in changed:
        print(("would rewrite " if check else "rewrote ") + rel)
    return 1 if check and changed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
