"""Back-to-back vectors: input sequences, their compact encoding, and the expected outputs.

A *vector* is a list of :class:`Case`; a case is a list of items, each a :class:`Step` (one
value per input channel of the unit under test, int32) or an :class:`Event` (reset, command).
The same vector is

* encoded as bytecode (:func:`encode`) and compiled into the target program as a C array
  (:func:`c_source`; program memory on AVR, no file I/O on any target), where
  ``support/pil_runner.c`` decodes it and streams one text line per step back to the host;
* run through the unit under test's bit-exact Python model (:func:`expected`), which gives the
  lines the target must print, byte for byte.

Bytecode (see support/pil.h): ``CASE id``, ``STEP d[nin]``, ``REPEAT n``, ``EVENT kind n a[n]``,
``END``.  Steps carry per-channel *differences* modulo 2^32 as zigzag LEB128 varints (a slowly
moving position costs one byte), and a run of steps with equal differences (idle: all zero;
constant speed: the same increment) collapses into one ``REPEAT``.  Channels restart at 0 at
every CASE, so each case decodes on its own.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Iterable, Protocol, Sequence, Union

from climbgen.codegen.models.ints import MASK32, to_int32

from .c_text import driver_text

OP_END, OP_CASE, OP_STEP, OP_REPEAT, OP_EVENT = 0, 1, 2, 3, 4
#: FNV-1a offset basis and prime (32 bit), as in pil_runner.c.
FNV_OFFSET, FNV_PRIME = 2166136261, 16777619


#: x reduced modulo 2^32 into [-2^31, 2^31)
int32 = to_int32


@dataclass(frozen=True)
class Step:
    """One step: the absolute value of every input channel (int32, in channel order)."""

    inputs: tuple[int, ...]


@dataclass(frozen=True)
class Event:
    """A call between steps (reset, command): ``kind`` selects it, ``args`` are int32."""

    kind: int
    args: tuple[int, ...] = ()


Item = Union[Step, Event]


@dataclass
class Case:
    """A named input sequence; ``purpose`` says which property it exercises (for reports)."""

    name: str
    purpose: str
    items: list[Item] = field(default_factory=list)

    @property
    def steps(self) -> int:
        """Number of steps in the case."""
        return sum(1 for it in self.items if isinstance(it, Step))


class Model(Protocol):
    """A bit-exact model of a unit under test (one fresh instance per vector run)."""

    def event(self, kind: int, args: tuple[int, ...]) -> int:
        """Apply an event; return the int32 value the target prints for it."""

    def step(self, inputs: tuple[int, ...]) -> list[int]:
        """One step; return the int32 outputs (outputs, then internal states)."""


# ---------------------------------------------------------------------------------- encoding
def _uvar(v: int) -> bytes:
    if not 0 <= v <= MASK32:
        raise ValueError(f"uvar {v} out of 32-bit range")
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _svar(v: int) -> bytes:
    v = int32(v)
    return _uvar(((v << 1) ^ (v >> 31)) & MASK32)


def encode(cases: Sequence[Case], nin: int, first_id: int = 0) -> bytes:
    """The bytecode of a vector for a unit under test with ``nin`` input channels.

    first_id: id of the first case (a vector split over several programs keeps its ids).
    """
    out = bytearray()
    for cid, case in enumerate(cases, start=first_id):
        out.append(OP_CASE)
        out += _uvar(cid)
        values = [0] * nin
        last: tuple[int, ...] | None = None
        run = 0
        for item in case.items:
            if isinstance(item, Event):
                if run:
                    out.append(OP_REPEAT)
                    out += _uvar(run)
                    run = 0
                if not 0 <= item.kind <= 255 or len(item.args) > 255:
                    raise ValueError(f"{case.name}: bad event {item}")
                out += bytes((OP_EVENT, item.kind, len(item.args)))
                for a in item.args:
                    out += _svar(a)
                continue
            if len(item.inputs) != nin:
                raise ValueError(f"{case.name}: step with {len(item.inputs)} inputs, need {nin}")
            delta = tuple((int32(v) - values[k]) & MASK32 for k, v in enumerate(item.inputs))
            values = [int32(v) for v in item.inputs]
            if delta == last:
                run += 1
                continue
            if run:
                out.append(OP_REPEAT)
                out += _uvar(run)
                run = 0
            out.append(OP_STEP)
            for d in delta:
                out += _svar(d)
            last = delta
        if run:
            out.append(OP_REPEAT)
            out += _uvar(run)
    out.append(OP_END)
    return bytes(out)


def decode(data: bytes, nin: int) -> list[list[Item]]:
    """Inverse of :func:`encode` (mirrors pil_runner.c): the items of every case."""
    pos = 0

    def byte() -> int:
        nonlocal pos
        if pos >= len(data):
            raise ValueError("vector ends early")
        pos += 1
        return data[pos - 1]

    def uvar() -> int:
        v, shift = 0, 0
        while True:
            if shift > 28:
                raise ValueError("varint too long")
            b = byte()
            v |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return v & MASK32

    def svar() -> int:
        z = uvar()
        return int32((z >> 1) ^ (-(z & 1) & MASK32))

    cases: list[list[Item]] = []
    values: list[int] = []
    delta: list[int] = []
    while True:
        op = byte()
        if op == OP_END:
            return cases
        if op == OP_CASE:
            uvar()
            cases.append([])
            values, delta = [0] * nin, [0] * nin
        elif op in (OP_STEP, OP_REPEAT):
            n = 1
            if op == OP_STEP:
                delta = [svar() for _ in range(nin)]
            else:
                n = uvar()
            for _ in range(n):
                values = [int32(v + d) for v, d in zip(values, delta)]
                cases[-1].append(Step(tuple(values)))
        elif op == OP_EVENT:
            kind, n = byte(), byte()
            cases[-1].append(Event(kind, tuple(svar() for _ in range(n))))
        else:
            raise ValueError(f"bad opcode {op} at byte {pos - 1}")


def c_source(data: bytes, what: str) -> str:
    """pil_vector.c: the bytecode as a const array (``PIL_IN_FLASH``: program memory on AVR)."""
    rows = [", ".join(f"0x{b:02x}" for b in data[i:i + 16]) for i in range(0, len(data), 16)]
    return driver_text("vector.c", what=what, size=len(data), rows=rows)


# ---------------------------------------------------------------------------------- expected
def _hex(v: int) -> str:
    """Tag-line number: 8 hex digits of the 32-bit two's complement."""
    return f"{v & MASK32:08x}"


def num(v: int) -> str:
    """Step-line number: signed hex without leading zeros, as pil_runner.c prints it."""
    v = int32(v)
    return f"{v:x}" if v >= 0 else f"-{-v:x}"


def _mix(h: int, values: Sequence[int]) -> int:
    """FNV-1a (32 bit) of ``h`` continued over the 32-bit two's complement of each value, its
    bytes least significant first (as pil_runner.c hashes them)."""
    for b in struct.pack(f"<{len(values)}I", *(v & MASK32 for v in values)):
        h = ((h ^ b) * FNV_PRIME) & MASK32
    return h


@dataclass
class Record:
    """What one case prints, in order: ``lines`` (the ``C`` line first, then one per item, ``R``
    compression undone) and ``values`` (every step output and event value, for the hash)."""

    lines: list[str]
    values: list[int]


@dataclass
class Expected:
    """What the target must print after its ``Z`` line: ``lines`` (incl. the final ``H``), and
    for each line the (case index, step index in the case, or -1) it belongs to."""

    lines: list[str]
    where: list[tuple[int, int]]
    hash: int


def model_records(cases: Sequence[Case], make_model: "ModelFactory",
                  first_id: int = 0) -> list[Record]:
    """Run the cases through a fresh model; format every line exactly like pil_runner.c."""
    model = make_model()
    out = []
    for ci, case in enumerate(cases):
        rec = Record(["C " + _hex(first_id + ci)], [])
        for item in case.items:
            if isinstance(item, Event):
                ret = int32(model.event(item.kind, item.args))
                rec.values.append(ret)
                rec.lines.append("E " + _hex(ret))
                continue
            outs = [int32(v) for v in model.step(tuple(int32(v) for v in item.inputs))]
            rec.values += outs
            rec.lines.append(" ".join(num(v) for v in outs))
        out.append(rec)
    return out


def text_records(lines: Sequence[str], cases: Sequence[Case], first_id: int = 0) -> list[Record]:
    """Split a reference run's expanded output (no ``Z``/``H`` lines) into per-case records,
    checking that it has the shape the cases imply.  Raises ValueError otherwise."""
    out = []
    k = 0
    for ci, case in enumerate(cases):
        want_c = "C " + _hex(first_id + ci)
        if k >= len(lines) or lines[k] != want_c:
            raise ValueError(f"reference output: expected '{want_c}' at line {k}")
        n = len(case.items)
        body = list(lines[k + 1:k + 1 + n])
        if len(body) != n:
            raise ValueError(f"reference output ends inside case {first_id + ci}")
        values: list[int] = []
        for item, line in zip(case.items, body):
            fields = line.split()
            if isinstance(item, Event) != (fields[:1] == ["E"]):
                raise ValueError(f"reference output: unexpected line '{line}' in case "
                                 f"{first_id + ci}")
            values += [int32(int(f, 16)) for f in (fields[1:] if fields[0] == "E" else fields)]
        out.append(Record([want_c, *body], values))
        k += 1 + n
    return out


def assemble(records: Sequence[Record], cases: Sequence[Case]) -> Expected:
    """The expected output of a program running exactly these cases (hash line included)."""
    lines: list[str] = []
    where: list[tuple[int, int]] = []
    h = FNV_OFFSET
    for ci, (rec, case) in enumerate(zip(records, cases)):
        lines.append(rec.lines[0])
        where.append((ci, -1))
        si = 0
        for item, line in zip(case.items, rec.lines[1:]):
            lines.append(line)
            where.append((ci, si))
            if isinstance(item, Step):
                si += 1
        h = _mix(h, rec.values)
    lines.append("H " + _hex(h))
    where.append((-1, -1))
    return Expected(lines, where, h)


def expected(cases: Sequence[Case], make_model: "ModelFactory", first_id: int = 0) -> Expected:
    """Run the vector through a fresh model and format the lines exactly like pil_runner.c
    (without its ``R n`` compression: :func:`climbgen.sim.pil.compare.expand` undoes that)."""
    return assemble(model_records(cases, make_model, first_id), cases)


class ModelFactory(Protocol):
    def __call__(self) -> Model: ...


def total_steps(cases: Iterable[Case]) -> int:
    """Number of steps in a vector."""
    return sum(c.steps for c in cases)


def split(cases: Sequence[Case], nin: int, budget: int | None) -> list[tuple[int, list[Case]]]:
    """Pack consecutive cases into chunks whose bytecode fits ``budget`` bytes (None: one chunk).

    Returns (id of the first case, cases) per chunk.  Valid because every case starts with an
    event that resets the unit under test completely, so a chunk can start a fresh program.
    """
    if budget is None:
        return [(0, list(cases))]
    # a vector's bytecode is its cases' (each encoded with its own id) and one OP_END byte, so
    # a chunk's size is the sum of its cases' sizes, each encoded once
    sizes = [len(encode([case], nin, i)) - 1 for i, case in enumerate(cases)]
    chunks: list[tuple[int, list[Case]]] = []
    cur: list[Case] = []
    start = 0
    used = 1                                   # OP_END
    for i, case in enumerate(cases):
        if cur and used + sizes[i] > budget:
            chunks.append((start, cur))
            cur, start, used = [], i, 1
        if 1 + sizes[i] > budget:
            raise ValueError(f"case '{case.name}' alone needs more than {budget} bytes")
        cur.append(case)
        used += sizes[i]
    if cur:
        chunks.append((start, cur))
    return chunks
