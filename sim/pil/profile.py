"""Where a probe's cycles or instructions go: split an address profile by function, source
line and instruction class, from the program's symbols, disassembly and line table (binutils of
the target).  Used by :mod:`climbgen.sim.pil.cost`; exact, because the profiles are.
"""

from __future__ import annotations

import bisect
import re
import subprocess
from collections import defaultdict
from pathlib import Path
from typing import Iterable

from .targets import Program, Target


def tool(t: Target, name: str) -> str:
    """The binutils program ``name`` of the target's toolchain (avr-nm, arm-none-eabi-nm, ...)."""
    return {"avr": "avr-", "m3": "arm-none-eabi-", "m0plus": "arm-none-eabi-"}[t.name] + name


_BINUTILS_CACHE: dict[tuple[str, str, float], str] = {}


def _binutil(t: Target, name: str, args: list[str], elf: Path) -> str:
    """stdout of a binutils tool on an ELF (cached per file version)."""
    key = (name + " ".join(args), str(elf), elf.stat().st_mtime)
    if key not in _BINUTILS_CACHE:
        _BINUTILS_CACHE[key] = subprocess.run([tool(t, name), *args, str(elf)],
                                              capture_output=True, text=True, check=True).stdout
    return _BINUTILS_CACHE[key]


def symbols(t: Target, elf: Path) -> tuple[list[int], list[str], dict[str, int]]:
    """Function start addresses (sorted), their names, and sizes by name."""
    out = _binutil(t, "nm", ["-n", "-S"], elf)
    addrs: list[int] = []
    names: list[str] = []
    sizes: dict[str, int] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "Tt":
            addr = int(parts[0], 16) & ~1
            addrs.append(addr)
            names.append(parts[3])
            sizes[parts[3]] = int(parts[1], 16)
        elif len(parts) == 3 and parts[1] in "Tt" and not parts[2].startswith("."):
            addrs.append(int(parts[0], 16) & ~1)
            names.append(parts[2])
    return addrs, names, sizes


def _func(addrs: list[int], names: list[str], pc: int) -> str:
    i = bisect.bisect_right(addrs, pc) - 1
    return names[i] if i >= 0 else "?"


_MNEMONICS_CACHE: dict[tuple[str, float], tuple[dict[int, str], set[int]]] = {}


def _mnemonics(t: Target, elf: Path) -> tuple[dict[int, str], set[int]]:
    """:func:`_parse_mnemonics`, cached per file version."""
    key = (str(elf), elf.stat().st_mtime)
    if key not in _MNEMONICS_CACHE:
        _MNEMONICS_CACHE[key] = _parse_mnemonics(t, elf)
    return _MNEMONICS_CACHE[key]


def _parse_mnemonics(t: Target, elf: Path) -> tuple[dict[int, str], set[int]]:
    """Mnemonic at every address, and the addresses of the loop control (``dec``/``brne``) of
    bit-by-bit shift loops (AVR: a 32-bit shift by a constant that is not a whole number of bytes
    compiles, at -Os, into a loop of one-bit shifts; its counter belongs to the shift)."""
    out = _binutil(t, "objdump", ["-d"], elf)
    pat = re.compile(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{2,8}\s)+\s*([a-z][a-z0-9.]*)(.*)$")
    rows: list[tuple[int, str, str]] = []
    for line in out.splitlines():
        g = pat.match(line)
        if g:
            rows.append((int(g.group(1), 16), g.group(2), g.group(3)))
    mn = {pc: m for pc, m, _ in rows}
    loops: set[int] = set()
    if t.name == "avr":
        shifts = dict(_AVR_CLASSES)["shift/rotate"]
        index = {pc: i for i, (pc, _, _) in enumerate(rows)}
        for i, (pc, m, rest) in enumerate(rows):
            tgt = re.search(r";\s*0x([0-9a-f]+)", rest)
            if m != "brne" or not tgt or int(tgt.group(1), 16) >= pc:
                continue
            j = index.get(int(tgt.group(1), 16))
            body = rows[j:i] if j is not None else []
            if body and body[-1][1] == "dec" and all(b[1] in shifts for b in body[:-1]):
                loops.update((body[-1][0], pc))
    return mn, loops


def _lines(t: Target, elf: Path, pcs: Iterable[int]) -> dict[int, tuple[str, str]]:
    """Per address: (file:line, where) with ``where`` the innermost function and, for code
    inlined from a helper, the line of its call site (``gpi_asr, called at line 129``)."""
    pcs = sorted(set(pcs))
    if not pcs:
        return {}
    out = subprocess.run([tool(t, "addr2line"), "-a", "-f", "-i", "-e", str(elf),
                          *(hex(p) for p in pcs)], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    frames: dict[int, list[tuple[str, str]]] = {}
    cur: list[tuple[str, str]] = []
    k = 0
    while k < len(out):
        if out[k].startswith("0x"):
            cur = frames.setdefault(int(out[k], 16), [])
            k += 1
            continue
        cur.append((out[k], out[k + 1].split(" (discriminator")[0]))
        k += 2
    res = {}
    for pc, fr in frames.items():
        func, loc = fr[0]
        if loc.startswith("??") or loc.endswith(":0") or loc.endswith(":?"):
            continue
        where = func if len(fr) == 1 else f"{func}, called at line {fr[-1][1].rsplit(':', 1)[1]}"
        res[pc] = (loc, where)
    return res


_FUNC_DEF = re.compile(r"^[A-Za-z_][\w \t*]*?\b(\w+)\s*\([^;]*$")
_AVR_CLASSES = (
    ("multiply", ("mul", "muls", "mulsu", "fmul", "fmuls", "fmulsu")),
    ("shift/rotate", ("lsl", "lsr", "asr", "ror", "rol", "swap")),
    ("add/sub/logic/compare", ("add", "adc", "adiw", "sub", "subi", "sbc", "sbci", "sbiw", "and",
                               "andi", "or", "ori", "eor", "com", "neg", "inc", "dec", "tst",
                               "clr", "ser", "cp", "cpc", "cpi", "cpse", "sbrc", "sbrs", "bst",
                               "bld", "sbr", "cbr")),
    ("load/store/move", ("ld", "ldd", "lds", "st", "std", "sts", "mov", "movw", "ldi", "push",
                         "pop", "in", "out", "lpm")),
)
_ARM_CLASSES = (
    ("multiply", ("mul", "muls", "mla", "mls", "smull", "umull", "smlal", "umlal", "smulbb")),
    ("shift/rotate", ("lsl", "lsls", "lsr", "lsrs", "asr", "asrs", "ror", "rors")),
    ("add/sub/logic/compare", ("add", "adds", "adc", "adcs", "sub", "subs", "sbc", "sbcs", "rsb",
                               "rsbs", "and", "ands", "orr", "orrs", "eor", "eors", "bic",
                               "bics", "mvn", "mvns", "cmp", "cmn", "tst", "teq", "neg",
                               "negs", "sxth", "sxtb", "uxth", "uxtb", "ssat", "usat", "clz")),
    ("load/store/move", ("ldr", "ldrd", "ldrh", "ldrsh", "ldrb", "ldrsb", "ldm", "ldmia", "str",
                         "strd", "strh", "strb", "stm", "stmia", "push", "pop", "mov", "movs",
                         "movw", "movt")),
)
_COND = ("eq", "ne", "cs", "cc", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt",
         "gt", "le", "al")


def _classify(target: str, mnemonic: str, func: str, in_shift_loop: bool = False) -> str:
    if in_shift_loop:
        return "shift/rotate"
    if func.startswith(("__mul", "__umul", "__usmul", "__aeabi_lmul", "__muldi")):
        return "multiply"
    if func.startswith(("__ashl", "__ashr", "__lshr", "__aeabi_l")):
        return "shift/rotate"
    if func.startswith(("__div", "__udiv", "__aeabi_i", "__aeabi_ui", "__mod", "__umod")):
        return "divide"
    mn = mnemonic.split(".")[0]
    classes = _AVR_CLASSES if target == "avr" else _ARM_CLASSES
    cands = [mn] + ([mn[:-2]] if len(mn) > 3 and mn[-2:] in _COND else [])
    for cand in cands:
        for name, members in classes:
            if cand in members:
                return name
    return "branch/call/return"


def split(pc_cost: dict[int, int], calls: int, prog: Program, t: Target,
             overhead: float, generated: set[str]) -> tuple[list, list, list, list[str]]:
    """Per-call split of a probe's profile by function, instruction class and source line."""
    addrs, names, _ = symbols(t, prog.elf)
    mn, loops = _mnemonics(t, prog.elf)
    loc = _lines(t, prog.elf, pc_cost)
    by_func: dict[str, float] = defaultdict(float)
    by_class: dict[str, float] = defaultdict(float)
    by_line: dict[tuple[str, str], float] = defaultdict(float)
    helpers: set[str] = set()
    for pc, c in pc_cost.items():
        f = _func(addrs, names, pc)
        per = c / calls
        key = "call set-up/return" if f.startswith("pil_") else f
        by_func[key] += per
        if f.startswith("__"):
            helpers.add(f)
        if not f.startswith("pil_"):
            by_class[_classify(t.name, mn.get(pc, "?"), f, pc in loops)] += per
        if pc in loc and Path(loc[pc][0].rsplit(":", 1)[0]).stem in generated:
            by_line[loc[pc]] += per
    by_func["call set-up/return"] -= overhead
    by_class["call set-up/return"] = by_func["call set-up/return"]
    src_cache: dict[str, list[str]] = {}

    def rows_of(path: str) -> list[str]:
        if path not in src_cache:
            try:
                src_cache[path] = Path(path).read_text().splitlines()
            except OSError:
                src_cache[path] = []
        return src_cache[path]

    def describe(location: str, where: str) -> str:
        """'<function>: <code>', naming an inlined helper by the definition around the line."""
        path, _, line = location.rpartition(":")
        rows = rows_of(path)
        n = int(line) if line.isdigit() else 0
        code = rows[n - 1].strip() if 0 < n <= len(rows) else ""
        enclosing = ""
        for k in range(min(n, len(rows)) - 1, -1, -1):
            m = _FUNC_DEF.match(rows[k])
            if m:
                enclosing = m.group(1)
                break
        func = where.split(",")[0]
        if enclosing and enclosing != func:
            where = f"{enclosing}, inlined into {where}"
        return f"{where}: {code}"

    lines = sorted(((f"{Path(k.rsplit(':', 1)[0]).name}:{k.rsplit(':', 1)[1]}", v,
                     describe(k, fn)) for (k, fn), v in by_line.items()),
                   key=lambda x: (-x[1], x[0]))
    return (sorted(by_func.items(), key=lambda x: (-x[1], x[0])),
            sorted(by_class.items(), key=lambda x: (-x[1], x[0])), lines, sorted(helpers))
