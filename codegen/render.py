"""Render the design data into file texts: ``render(data) -> {relative path: text}``.

No file is touched here (only the CLI writes).  Each template is named after its output file;
:data:`TEMPLATES` is the one table of (template, output, comment style).  Every output starts with
a do-not-edit banner naming the climbgen version and the design inputs, and ends the banner with
a hash of the body so that a hand edit can be detected before anything is overwritten.
"""

from __future__ import annotations

import hashlib
import json
import re
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import jinja2

from .config_keys import markdown as key_table
from .firmware_data import MEMORY_SCRIPTS
from .jinja_cache import bytecode_cache

HASH_TAG = "climbgen-body-sha256"
HASH_RE = re.compile(HASH_TAG + r": ([0-9a-f]{64})")

#: (template, output path, comment style)
TEMPLATES: tuple[tuple[str, str, str], ...] = (
    ("climbgen_config.h.j2", "climbgen_config.h", "c"),
    ("climbgen_util.h.j2", "climbgen_util.h", "c"),
    ("gpi_controller.h.j2", "gpi_controller.h", "c"),
    ("gpi_controller.c.j2", "gpi_controller.c", "c"),
    ("hal.h.j2", "hal.h", "c"),
    ("encoder.h.j2", "encoder.h", "c"),
    ("encoder.c.j2", "encoder.c", "c"),
    ("l298n.h.j2", "l298n.h", "c"),
    ("l298n.c.j2", "l298n.c", "c"),
    ("fault.h.j2", "fault.h", "c"),
    ("fault.c.j2", "fault.c", "c"),
    ("climbgen.h.j2", "climbgen.h", "c"),
    ("climbgen.c.j2", "climbgen.c", "c"),
    ("Makefile.j2", "Makefile", "hash"),
    ("ports/host/README.md.j2", "ports/host/README.md", "md"),
    ("ports/host/host_port.h.j2", "ports/host/host_port.h", "c"),
    ("ports/host/hal_host.c.j2", "ports/host/hal_host.c", "c"),
    ("ports/host/host_batch.h.j2", "ports/host/host_batch.h", "c"),
    ("ports/host/host_batch.c.j2", "ports/host/host_batch.c", "c"),
    ("ports/host/main.c.j2", "ports/host/main.c", "c"),
    ("ports/avr/README.md.j2", "ports/avr/README.md", "md"),
    ("ports/avr/library.properties.j2", "ports/avr/library.properties", "hash"),
    ("ports/avr/main.c.j2", "ports/avr/main.c", "c"),
    ("ports/avr/avr_port.h.j2", "ports/avr/avr_port.h", "c"),
    ("ports/avr/hal_avr.c.j2", "ports/avr/hal_avr.c", "c"),
    ("ports/avr/examples/climbgen_move/climbgen_move.ino.j2",
     "ports/avr/examples/climbgen_move/climbgen_move.ino", "c"),
    ("ports/cortex-m/README.md.j2", "ports/cortex-m/README.md", "md"),
    ("ports/cortex-m/stm32.h.j2", "ports/cortex-m/stm32.h", "c"),
    ("ports/cortex-m/stm32_port.h.j2", "ports/cortex-m/stm32_port.h", "c"),
    ("ports/cortex-m/hal_stm32.c.j2", "ports/cortex-m/hal_stm32.c", "c"),
    ("ports/cortex-m/startup.c.j2", "ports/cortex-m/startup.c", "c"),
    ("ports/cortex-m/main.c.j2", "ports/cortex-m/main.c", "c"),
    ("ports/cortex-m/sections.ld.j2", "ports/cortex-m/sections.ld", "c"),
    *(("ports/cortex-m/memory.ld.j2", path, "c") for path in MEMORY_SCRIPTS),
    ("trajectory.h.j2", "trajectory.h", "c"),
    ("trajectory.c.j2", "trajectory.c", "c"),
    ("experiment.h.j2", "experiment.h", "c"),
    ("experiment.c.j2", "experiment.c", "c"),
    ("ports/avr/examples/climbgen_experiment/climbgen_experiment.ino.j2",
     "ports/avr/examples/climbgen_experiment/climbgen_experiment.ino", "c"),
    ("ports/avr/examples/climbgen_controller/climbgen_controller.ino.j2",
     "ports/avr/examples/climbgen_controller/climbgen_controller.ino", "c"),
    ("ports/avr/library.json.j2", "ports/avr/library.json", "json"),
    ("library.json.j2", "library.json", "json"),
    ("CMakeLists.txt.j2", "CMakeLists.txt", "hash"),
    ("ports/cortex-m/arm-none-eabi.cmake.j2", "ports/cortex-m/arm-none-eabi.cmake", "hash"),
    ("REPORT.md.j2", "REPORT.md", "md"),
)


#: Outputs of the STM32 targets themselves; ports/cortex-m keeps startup.c and sections.ld for
#: the QEMU runs of the host example even when no STM32 target can drive the robot.
_STM32_ONLY = ("ports/cortex-m/README.md", "ports/cortex-m/stm32.h", "ports/cortex-m/stm32_port.h",
               "ports/cortex-m/hal_stm32.c", "ports/cortex-m/main.c", "library.json",
               "CMakeLists.txt", "ports/cortex-m/arm-none-eabi.cmake")


def emitted(path: str, data: dict[str, Any]) -> bool:
    """Is ``path`` part of the tree?  A port that cannot drive the robot's axes is left out
    (``d["firmware"]["left_out"]``, one warning line each at generation)."""
    ports = data["firmware"]["ports"]
    if path.startswith("ports/avr/"):
        return bool(ports["avr"]["fits"])
    if path in _STM32_ONLY:
        return bool(ports["cortex_m"]["targets"])
    if path.endswith(".ld") and path in MEMORY_SCRIPTS:
        return path in ports["cortex_m"]["memory"]
    return True


def template_dir() -> Path:
    """The installed templates (package data), or the source tree's ``templates/``."""
    try:
        path = Path(str(resources.files("climbgen.templates")))
        if (path / TEMPLATES[0][0]).is_file():
            return path
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parent.parent / "templates"


def _fmt(x: float, digits: int = 6) -> str:
    """One number format for every template: ``digits`` significant digits."""
    return f"{x:.{digits}g}"


def _c_int32(x: int) -> str:
    """An int32 literal that is portable to 16-bit-int targets."""
    return f"INT32_C({x})"


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """The Jinja2 environment: strict, whitespace-controlled, one number filter.

    One per process: it caches the compiled templates (compiling them is most of a render;
    ``climbgen tune`` and ``climbgen sim`` render many designs).  jinja2 re-checks each
    template file's modification time, so edited templates are still picked up.  Compiled
    templates are also kept on disk between processes (:mod:`jinja_cache`)."""
    options: dict[str, Any] = {"trim_blocks": True, "lstrip_blocks": True,
                               "keep_trailing_newline": True, "autoescape": False}
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(template_dir())),
        undefined=jinja2.StrictUndefined,
        bytecode_cache=bytecode_cache({**options, "undefined": "StrictUndefined"}),
        **options,
    )
    env.filters["num"] = _fmt
    env.filters["i32"] = _c_int32
    env.filters["cid"] = lambda s: str(s).upper()
    # the robot.toml key tables (codegen/config_keys.py), e.g. the Cortex-M port's README
    env.globals["key_table"] = key_table
    return env


def inputs_summary(data: dict[str, Any]) -> list[str]:
    """The design inputs, one short line each, for the banners."""
    lines = [f"ts = {data['ts']:g} s, discretization = {data['discretization']}, "
             f"pwm_top = {data['pwm_top']}"]
    for name in data["axis_order"]:
        ax = data["axes"][name]
        lines.append(f"axis {name}: A = {ax['A']:g}, B = {ax['B']:g}, counts_per_rev = "
                     f"{ax['counts_per_rev']}, pole = {ax['pole']:g}")
    return lines


def body_hash(body: str) -> str:
    """SHA-256 of a generated file's body (everything after the banner)."""
    return hashlib.sha256(body.encode("utf-8")).hexdigest()


def _banner(path: str, style: str, data: dict[str, Any], digest: str) -> str:
    head = [f"{path}: generated by climbgen {data['climbgen_version']}. DO NOT EDIT: "
            "regenerate it instead.", "Design inputs:"]
    head += ["  " + line for line in inputs_summary(data)]
    head.append(f"{HASH_TAG}: {digest}")
    if style == "c":
        return "/*\n" + "".join(f" * {line}\n" for line in head) + " */\n"
    if style == "md":
        return "<!--\n" + "".join(f"  {line}\n" for line in head) + "-->\n"
    if style == "hash":
        return "".join(f"# {line}\n" for line in head)
    raise ValueError(style)


def with_banner(path: str, style: str, body: str, data: dict[str, Any]) -> str:
    """Prefix ``body`` with its banner."""
    return _banner(path, style, data, body_hash(body)) + body


def split_banner(text: str) -> tuple[str | None, str]:
    """Return (recorded hash, body) of a generated file, or (None, text) if it has no banner."""
    for end_marker in (" */\n", "-->\n"):
        idx = text.find(end_marker)
        if idx != -1:
            head = text[: idx + len(end_marker)]
            m = HASH_RE.search(head)
            if m and head.count("\n") < 40:
                return m.group(1), text[idx + len(end_marker):]
    lines = text.splitlines(keepends=True)
    for i, line in enumerate(lines[:40]):
        if not line.startswith("#"):
            break
        m = HASH_RE.search(line)
        if m:
            return m.group(1), "".join(lines[i + 1:])
    return None, text


def json_with_banner(obj: dict[str, Any], data: dict[str, Any]) -> str:
    """A JSON object, sorted, with a ``_generated`` banner entry first (JSON has no comments;
    tools that read the file, e.g. PlatformIO's manifest parser, ignore the unknown key)."""
    body = json.dumps(obj, sort_keys=True, indent=2) + "\n"
    banner = {"_generated": {
        "by": f"climbgen {data['climbgen_version']}",
        "note": "DO NOT EDIT: regenerate it instead",
        "inputs": inputs_summary(data),
        HASH_TAG: body_hash(body),
    }}
    return json.dumps({**banner, **obj}, sort_keys=True, indent=2) + "\n"


def design_json(data: dict[str, Any]) -> str:
    """design.json: the render input, sorted, with a ``_generated`` banner entry first."""
    return json_with_banner(data, data)


def json_hash(text: str) -> tuple[str | None, str]:
    """(recorded hash, recomputed hash) of a design.json text."""
    try:
        obj = json.loads(text)
        recorded = obj.pop("_generated")[HASH_TAG]
    except (ValueError, KeyError, TypeError):
        return None, ""
    return recorded, body_hash(json.dumps(obj, sort_keys=True, indent=2) + "\n")


def render(data: dict[str, Any], extra: tuple[tuple[str, str, str], ...] = (),
           only: Callable[[str], bool] | None = None) -> dict[str, str]:
    """All output files as {relative path: text}; ``only``: just the paths it accepts (the
    build cache renders the host library's files, not the whole tree)."""
    env = environment()
    out: dict[str, str] = {}
    for template, path, style in (*TEMPLATES, *extra):
        if not emitted(path, data) or (only is not None and not only(path)):
            continue
        body = env.get_template(template).render(d=data, path=path)
        if style == "json":
            out[path] = json_with_banner(json.loads(body), data)
            continue
        out[path] = with_banner(path, style, body, data)
    out["design.json"] = design_json(data)
    return {p: t for p, t in sorted(out.items()) if only is None or only(p)}
