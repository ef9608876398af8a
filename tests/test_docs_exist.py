"""Every command, make target, file and config key that README.md, ``--help`` and REPORT.md name
in backticks exists: checked against the real CLI, both Makefiles, the repository, the generated
tree and climbgen.codegen.config at test time (so a new correct name passes and a wrong one
fails)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import click
import pytest

from climbgen.codegen import config, config_keys, pipeline, render
from climbgen.cli import cli

ROOT = Path(__file__).resolve().parent.parent
#: Files written on demand into a generated tree by explicit steps (docs say which); other
#: bare *.md names must exist or be an output named by some command's --help.
ON_DEMAND = {"COST.md", "SIZES.md"}
#: Top-level entries of the repository a doc path may start with.
REPO_DIRS = ("docs/", "tests/", "sim/", "codegen/", "templates/", "firmware/", ".ci/")
TICKS = re.compile(r"`([^`\n]+)`")


def _targets(makefile: str) -> set[str]:
    out: set[str] = set()
    for line in makefile.splitlines():
        m = re.match(r"^([A-Za-z0-9_.\-$()/ ]+?)\s*:(?!=)", line)
        if m and "=" not in line.split(":")[0]:
            out.update(t for t in m.group(1).split() if "$" not in t and "/" not in t)
    return out


@pytest.fixture(scope="module")
def generated() -> dict[str, str]:
    return render.render(pipeline.build(config.paper_robot()))


def _help_texts() -> dict[str, str]:
    texts = {"climbgen --help": cli.get_help(click.Context(cli, info_name="climbgen"))}
    for name, cmd in cli.commands.items():
        texts[f"climbgen {name} --help"] = cmd.get_help(click.Context(cmd, info_name=name))
    return texts


def _documents(generated: dict[str, str]) -> dict[str, str]:
    return {"README.md": (ROOT / "README.md").read_text(encoding="utf-8"),
            "REPORT.md": generated["REPORT.md"], **_help_texts()}


def _options(cmd: click.Command) -> set[str]:
    return {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)} | {"--help", "-h"}


def check_command(words: list[str]) -> str:
    """'' or what is wrong with a ``climbgen ...`` command line."""
    group_opts = _options(cli)
    cmd: click.Command = cli
    opts = group_opts
    for w in words[1:]:
        if re.fullmatch(r"-?[0-9.e+-]+", w):
            continue  # a number, e.g. --pole -50
        if w.startswith("-"):
            name = w.split("=")[0]
            if name not in opts and name not in group_opts:
                return f"unknown option {name}"
        elif cmd is cli and re.fullmatch(r"[a-z][a-z-]*", w) and w in cli.commands:
            cmd = cli.commands[w]
            opts = _options(cmd) | group_opts
        elif cmd is cli and re.fullmatch(r"[a-z][a-z-]+", w) and not words[words.index(w) - 1] \
                .startswith("-"):
            return f"unknown subcommand {w}"
    return ""


def check_make(words: list[str], repo: set[str], tree: set[str], in_tree: bool) -> str:
    """'' or what is wrong with a ``make ...`` command line: ``make -C DIR t`` and, in a
    generated REPORT.md, ``make t`` name the generated Makefile's targets (unless the text says
    "in a climbgen checkout"); elsewhere either (README describes both)."""
    gen = "-C" in words
    skip = words.index("-C") + 1 if gen else -1
    targets = [w for i, w in enumerate(words[1:], start=1)
               if i != skip and re.fullmatch(r"[a-z][a-z0-9-]*", w)]
    known = tree if gen or in_tree else repo | tree
    bad = [t for t in targets if t not in known]
    return f"no make target {', '.join(bad)}" if bad else ""


def check_path(token: str, tree: set[str]) -> str:
    """'' or why a path-like token does not exist (placeholders and outputs are skipped)."""
    path = token.split()[0].rstrip(".,;:)")
    if any(c in path for c in "<>*{}$|") or "..." in path:
        return ""
    if not (path.startswith(REPO_DIRS) or (path.endswith(".md") and "/" not in path)):
        return ""  # outputs (build/..., results/...) and example files
    base = path.rstrip("/")
    if (ROOT / base).exists() or base in tree or base in ON_DEMAND:
        return ""
    if "/" not in base and any(re.search(rf"(?<![\w.-]){re.escape(base)}\b", h)
                               for h in _help_texts().values()):
        return ""  # an output a command's --help names (e.g. tune's tune.md)
    if base.startswith("firmware/") and base[len("firmware/"):] in tree:
        return ""
    if any(t.startswith(base + "/") for t in tree):
        return ""
    return f"no file {path}"


def check_key(token: str) -> str:
    """'' or why a robot.toml key (``key``, ``axes.<name>.key``, ``experiment.key``,
    ``stm32.<family>.key``, ``stm32.<family>.axes.<name>.key``) is unknown."""
    spelled = {config_keys.PREFIXES[scope] + name
               for scope in ("top", "axis", "experiment", "stm32", "stm32_axis")
               for name in config_keys.names(scope)}
    return "" if token in spelled else f"no key {token}"


def problems(doc: str, text: str, repo: set[str], tree_targets: set[str],
             tree: set[str]) -> list[str]:
    out = []
    for m in TICKS.finditer(text):
        token = m.group(1).strip()
        after = text[m.end():m.end() + 40]
        try:
            words = shlex.split(token)
        except ValueError:
            words = token.split()
        if not words:
            continue
        why = ""
        if words[0] == "climbgen" and len(words) > 1:
            why = check_command(words)
        elif words[0] == "make" and len(words) > 1:
            why = check_make(words, repo, tree_targets,
                             doc == "REPORT.md" and "climbgen checkout" not in after)
        elif "/" in token or token.endswith(".md"):
            why = check_path(token, tree)
        if why:
            out.append(f"{doc}: `{token}`: {why}")
    return out


HELP_PATH = re.compile(r"\b((?:codegen/)?docs/[\w.-]+\.md)")
HELP_OPTION = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]+)")


def help_problems(doc: str, text: str) -> list[str]:
    """--help has no backticks: every docs path and every --option it names must exist."""
    all_opts = _options(cli).union(*(_options(c) for c in cli.commands.values()))
    out = [f"{doc}: {m.group(1)}: no file" for m in HELP_PATH.finditer(text)
           if not (ROOT / m.group(1).removeprefix("codegen/")).is_file()]
    out += [f"{doc}: {m.group(1)}: no such option" for m in HELP_OPTION.finditer(text)
            if m.group(1) not in all_opts]
    return out


def test_help_names_real_options_and_docs() -> None:
    found = [p for doc, text in _help_texts().items() for p in help_problems(doc, text)]
    assert not found, "\n".join(found)
    assert help_problems("x", "see docs/nothing.md and --no-such-flag") == [
        "x: docs/nothing.md: no file", "x: --no-such-flag: no such option"]


def test_named_things_exist(generated: dict[str, str]) -> None:
    repo = _targets((ROOT / "Makefile").read_text(encoding="utf-8"))
    tree_targets = _targets(generated["Makefile"])
    tree = set(generated)
    found = []
    for doc, text in _documents(generated).items():
        found += problems(doc, text, repo, tree_targets, tree)
    assert not found, "\n".join(found)


def test_readme_key_tables_name_real_keys() -> None:
    """Every key in the first column of README's robot.toml key table is a config key."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("### robot.toml"):text.index("### What is generated")]
    keys = [m.group(1) for m in re.finditer(r"^\| `([^`]+)` \|", section, re.M)]
    assert len(keys) > 10
    bad = [k for k in keys if not k.startswith("fault_*") and check_key(k)]
    assert not bad, bad


def test_the_checker_finds_wrong_names(generated: dict[str, str]) -> None:
    """The checks are not vacuous: a wrong subcommand, option, target, file and key fail."""
    repo = _targets((ROOT / "Makefile").read_text(encoding="utf-8"))
    tree_targets = _targets(generated["Makefile"])
    tree = set(generated)
    assert {"test", "golden", "bench", "cost"} <= repo and {"host", "avr", "size"} <= tree_targets
    good = ("`climbgen sim --scenario case2 --out r/` `make bench` `make -C fw host` "
            "`docs/identify.md` `climbgen identify LOG --axis left` `axes.<name>.min_duty`")
    assert problems("x", good, repo, tree_targets, tree) == []
    for wrong in ("`climbgen simulate --out r/`", "`climbgen sim --scenarios all`",
                  "`make costs`", "`make -C fw cost`", "`docs/nothing.md`",
                  "`climbgen --tss 0.001`", "`NOTES.md`"):
        assert problems("x", wrong, repo, tree_targets, tree), wrong
    assert problems("REPORT.md", "`make cost`", repo, tree_targets, tree)
    assert not problems("REPORT.md", "`make cost` in a climbgen checkout", repo, tree_targets,
                        tree)
    assert check_key("axes.<name>.friction") and check_key("ts_s") and not check_key("ts")
