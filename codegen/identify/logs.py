"""Identification logs: parse the CSV, validate it, tell ramp from step experiments.

Format: CSV text, one header row naming at least the columns ``t,ref,pos,u`` (any order, extra
columns ignored), then one row per controller sample:

* ``t``   time, s, strictly increasing with a uniform step (the sample time Ts);
* ``ref`` reference, rad (ignored in a ramp log: write 0);
* ``pos`` measured wheel position, rad, a whole number of encoder counts times
  2 pi / counts_per_rev (write it with at least 7 significant digits);
* ``u``   PWM command applied from ``t`` to ``t + Ts``, fraction in [-1, 1].

Every check raises :class:`IdentifyError` with what is wrong and which experiment fixes it; a
log that passes is safe to fit.  All thresholds are module constants (documented in
docs/identify.md).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import IdentifyError

COLUMNS = ("t", "ref", "pos", "u")
#: Fewest samples any log must have.
MIN_SAMPLES = 500
#: Largest relative deviation of one time step from the median step.
MAX_DT_JITTER = 0.05
#: Allowed range of the sample time, s.
TS_RANGE = (1e-5, 0.1)
#: Tolerance on |u| <= 1 (PWM fraction).
U_TOL = 1e-6
#: Largest plausible wheel speed, rad/s; a faster jump is an encoder wrap or glitch.
MAX_SPEED_RAD_S = 200.0
#: Largest deviation of a position step from a whole number of counts.
COUNT_TOL = 0.2
#: A reference change of at least this many counts is a step.
STEP_MIN_COUNTS = 0.5
#: A ramp log changes u by more than MAX_RAMP_STEP (PWM) in at most MAX_RAMP_JUMPS of its
#: samples (jumps back to 0 at the end of a ramp are fine).
MAX_RAMP_STEP = 0.01
MAX_RAMP_JUMPS = 0.01
#: Smallest u range of a ramp log (PWM fraction).
MIN_RAMP_SPAN = 0.02
#: The wheel must travel at least this many counts forward and backward in a step log.
MIN_MOTION_COUNTS = 20
#: Tolerated deviation of the logged u from the P law: max(this, 2 * kp) PWM, 99th percentile.
P_LAW_TOL = 0.01
#: A wheel that does not move for this long with |u| >= STALL_DUTY is blocked or clipped
#: (a free wheel at rest under the P controller has |u| <= its static friction).
STALL_S = 0.1
STALL_DUTY = 0.3
#: If this fraction of the samples that break the P law sit at the extreme pos, pos is clipped.
CLIP_FRACTION = 0.8
#: Largest fraction of samples with u at +-1 in a step log.
MAX_SATURATED_FRACTION = 0.4


@dataclass(frozen=True)
class Log:
    """One parsed log; arrays have one entry per sample.

    Attributes:
        source: file name for messages.
        t: time, s.  ref: reference, rad.  pos: position, rad.  u: PWM fraction.
        ts: the sample time, s (median time step).
    """

    source: str
    t: np.ndarray
    ref: np.ndarray
    pos: np.ndarray
    u: np.ndarray
    ts: float

    def __len__(self) -> int:
        return len(self.t)


#: Bytes read per chunk by :func:`read` (the file is never held in memory as text).
CHUNK_BYTES = 4 << 20
#: Files at least this large report their reading progress.
PROGRESS_BYTES = 8 << 20


class _Reader:
    """Incremental parser: the header, then chunks of whole lines, then :meth:`finish`.

    Each chunk is parsed by numpy's C reader (``np.loadtxt``) into float arrays; a chunk it
    refuses is parsed again row by row by :meth:`_slow`, which names the first bad row
    (or accepts what the fast reader did not, e.g. quoted numbers).  Memory: twice the four
    float64 columns (32 bytes per sample) at the end, plus one chunk.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.names: list[str] | None = None
        self.idx: list[int] = []
        self.parts: list[np.ndarray] = []
        self.line_no = 1  # the line number of the next line fed

    def header(self, line: str) -> None:
        """Check the header row (the first line, BOM removed)."""
        src = self.source
        try:
            header = next(csv.reader([line]))
        except StopIteration:
            header = []
        except csv.Error as exc:
            raise IdentifyError(src, f"not CSV ({exc})", "write comma-separated values") from None
        names = [h.strip() for h in header]
        if not any(names):
            raise IdentifyError(src, "the log is empty",
                                "write a header row t,ref,pos,u and one row per sample")
        missing = [c for c in COLUMNS if c not in names]
        if missing:
            raise IdentifyError(src, f"missing column(s) {', '.join(missing)} (header has "
                                f"{', '.join(repr(n) for n in names)})",
                                "the first row must name the columns t,ref,pos,u")
        for c in COLUMNS:
            if names.count(c) > 1:
                raise IdentifyError(src, f"column {c} appears twice in the header",
                                    "name each of t,ref,pos,u once")
        self.names = names
        self.idx = [names.index(c) for c in COLUMNS]
        self.line_no = 2

    def feed(self, text: str) -> None:
        """Parse a chunk of whole lines (the last may lack its newline)."""
        assert self.names is not None
        first = self.line_no
        self.line_no += text.count("\n")
        if not text.strip():
            return
        try:
            arr = np.loadtxt(io.StringIO(text), delimiter=",", usecols=self.idx, dtype=float,
                             comments=None, ndmin=2, encoding=None)
            if arr.shape[1] != len(COLUMNS) or len(self.names) > max(self.idx) + 1 and \
                    not self._complete(text):
                raise ValueError("incomplete rows")
        except ValueError:
            arr = self._slow(text, first)
        if arr.size and not np.isfinite(arr).all():
            arr = self._slow(text, first)  # names the row of the NaN or infinity
        self.parts.append(arr)

    def _complete(self, text: str) -> bool:
        """Every non-blank row has at least as many fields as the header (fast check)."""
        assert self.names is not None
        need = len(self.names) - 1
        return all(ln.count(",") >= need for ln in text.splitlines() if ln.strip())

    def _slow(self, text: str, first: int) -> np.ndarray:
        """Row-by-row parse of one chunk with a precise message for the first bad row."""
        assert self.names is not None
        src, names, idx = self.source, self.names, self.idx
        data: list[tuple[float, float, float, float]] = []
        try:
            for line_no, row in enumerate(csv.reader(io.StringIO(text)), start=first):
                if not row or all(not f.strip() for f in row):
                    continue
                if len(row) < len(names):
                    raise IdentifyError(src, f"row {line_no} has {len(row)} fields, the header "
                                        f"has {len(names)}", "the log is truncated or garbled; "
                                        "record it again")
                values = []
                for col, i in zip(COLUMNS, idx):
                    raw = row[i].strip()
                    try:
                        v = float(raw)
                    except ValueError:
                        raise IdentifyError(src, f"row {line_no}, column {col}: {raw[:20]!r} "
                                            "is not a number", "write plain decimal "
                                            "numbers") from None
                    if not math.isfinite(v):
                        raise IdentifyError(src, f"row {line_no}, column {col} is {raw!r} "
                                            "(NaN or infinite)", "the logger lost or "
                                            "corrupted a sample; record the experiment "
                                            "again") from None
                    values.append(v)
                data.append((values[0], values[1], values[2], values[3]))
        except csv.Error as exc:
            raise IdentifyError(src, f"not CSV ({exc})", "write comma-separated values") from None
        return np.array(data, dtype=float).reshape(-1, len(COLUMNS))

    def finish(self) -> Log:
        """Check the whole log (length, time base, u range) and return it."""
        src = self.source
        if self.names is None:
            raise IdentifyError(src, "the log is empty",
                                "write a header row t,ref,pos,u and one row per sample")
        parts = self.parts or [np.empty((0, len(COLUMNS)))]
        self.parts = []
        cols = [np.concatenate([p[:, i] for p in parts]) for i in range(len(COLUMNS))]
        del parts
        return _checked(cols, src)


def _checked(cols: list[np.ndarray], source: str) -> Log:
    t, ref, pos, u = cols
    n = len(t)
    if n < MIN_SAMPLES:
        raise IdentifyError(source, f"only {n} samples (minimum {MIN_SAMPLES})",
                            "record a longer experiment")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0])
        raise IdentifyError(source, f"time is not increasing at row {k + 3} (t = {t[k]:.9g} "
                            f"then {t[k + 1]:.9g})", "log one row per sample in order, with "
                            "the controller's tick count times Ts as t")
    ts = float(np.median(dt))
    dev = np.abs(dt - ts) / ts
    if float(dev.max()) > MAX_DT_JITTER:
        k = int(np.argmax(dev))
        raise IdentifyError(source, f"time step is not uniform: {dt[k]:.6g} s at row {k + 3}, "
                            f"median {ts:.6g} s (tolerance {MAX_DT_JITTER:.0%})",
                            "log every controller sample (no gaps) and take t from the "
                            "controller's tick counter, not from the receiving PC")
    if not TS_RANGE[0] <= ts <= TS_RANGE[1]:
        raise IdentifyError(source, f"sample time {ts:g} s is outside {TS_RANGE[0]:g}.."
                            f"{TS_RANGE[1]:g} s", "t must be in seconds")
    worst = int(np.argmax(np.abs(u)))
    if abs(u[worst]) > 1.0 + U_TOL:
        raise IdentifyError(source, f"u = {u[worst]:.6g} at row {worst + 2} is outside [-1, 1]",
                            "log the PWM command as a fraction of full scale (duty / pwm_top), "
                            "not in timer ticks or percent")
    return Log(source=source, t=t, ref=ref, pos=pos, u=u, ts=ts)


def _chunks(text: str, size: int) -> list[str]:
    """``text`` cut into pieces of about ``size`` characters, each ending at a line end."""
    out, a = [], 0
    while a < len(text):
        b = text.find("\n", min(a + size, len(text)) - 1)
        b = len(text) if b < 0 else b + 1
        out.append(text[a:b])
        a = b
    return out


def parse(text: str, source: str) -> Log:
    """Parse and check the CSV text of a log (columns, numbers, time base, length, u range)."""
    if text.startswith("\ufeff"):
        text = text[1:]
    reader = _Reader(source)
    head, sep, rest = text.partition("\n")
    reader.header(head.rstrip("\r"))
    for chunk in _chunks(rest, CHUNK_BYTES):
        reader.feed(chunk)
    return reader.finish()


def read(path: Path, source: str | None = None,
         progress: Callable[[str], None] | None = None) -> Log:
    """Read and check a log file in chunks of ``CHUNK_BYTES`` (same result as :func:`parse`
    of its text); files of ``PROGRESS_BYTES`` or more report every 10 % to ``progress``."""
    src = str(path) if source is None else source
    try:
        fh = open(path, "rb")
    except FileNotFoundError:
        raise IdentifyError(src, "file does not exist") from None
    except IsADirectoryError:
        raise IdentifyError(src, "is a directory, not a log") from None
    except OSError as exc:
        raise IdentifyError(src, f"cannot be read ({exc.strerror})") from None
    reader = _Reader(src)
    with fh:
        try:
            total = os.fstat(fh.fileno()).st_size
            head = fh.readline(1 << 20)
            done, step = len(head), 10
            reader.header(_decode(head, src).removeprefix("\ufeff").rstrip("\r\n"))
            tail = b""
            while True:
                block = fh.read(CHUNK_BYTES)
                if not block:
                    break
                done += len(block)
                block = tail + block
                cut = block.rfind(b"\n") + 1
                tail = block[cut:]
                if cut:
                    reader.feed(_decode(block[:cut], src))
                if progress is not None and total >= PROGRESS_BYTES and \
                        done * 100 >= step * total:
                    progress(f"reading {src}: {done * 100 // total} % ({done / 1e6:.0f} of "
                             f"{total / 1e6:.0f} MB)")
                    step = done * 100 // total // 10 * 10 + 10
            if tail:
                reader.feed(_decode(tail, src))
        except OSError as exc:
            raise IdentifyError(src, f"cannot be read ({exc.strerror})") from None
    return reader.finish()


def _decode(raw: bytes, source: str) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise IdentifyError(source, "is not UTF-8 text", "write the log as plain CSV "
                            "text") from None


def counts(log: Log, counts_per_rev: int) -> np.ndarray:
    """The position in whole encoder counts (float array); checks quantization and jumps."""
    per_rad = counts_per_rev / (2.0 * math.pi)
    d = np.diff(log.pos) * per_rad
    frac = np.abs(d - np.round(d))
    if frac.size and float(frac.max()) > COUNT_TOL:
        k = int(np.argmax(frac))
        nz = np.abs(np.diff(log.pos))
        nz = nz[nz > 0]
        hint = ""
        if nz.size:
            guess = 2.0 * math.pi / float(nz.min())
            hint = f" (its smallest step is 2 pi/{guess:.0f} rad)"
        raise IdentifyError(log.source, f"pos changes by {d[k]:.3f} counts at row {k + 3}, not "
                            f"a whole number of counts of 2 pi/{counts_per_rev} rad{hint}",
                            "pass the --counts-per-rev of the encoder that recorded the log, "
                            "and log the raw count times 2 pi/counts_per_rev with at least 7 "
                            "significant digits")
    limit = MAX_SPEED_RAD_S * log.ts * per_rad
    jumps = np.flatnonzero(np.abs(d) > max(limit, 2.0))
    if jumps.size:
        k = int(jumps[0])
        raise IdentifyError(log.source, f"pos jumps by {d[k]:.6g} counts in one sample at row "
                            f"{k + 3} (faster than {MAX_SPEED_RAD_S:g} rad/s)",
                            "the encoder counter wrapped or glitched; log the unwrapped 32-bit "
                            "count and record the experiment again")
    c0 = round(float(log.pos[0]) * per_rad)
    return np.concatenate([[float(c0)], c0 + np.cumsum(np.round(d))])


def detect_kind(log: Log, counts_per_rev: int) -> str:
    """'step' if the reference changes, 'ramp' if it is constant and u changes smoothly."""
    per_rad = counts_per_rev / (2.0 * math.pi)
    if float(np.ptp(log.ref)) * per_rad >= STEP_MIN_COUNTS:
        return "step"
    jumps = float(np.mean(np.abs(np.diff(log.u)) > MAX_RAMP_STEP))
    if float(np.ptp(log.u)) >= MIN_RAMP_SPAN and jumps <= MAX_RAMP_JUMPS:
        return "ramp"
    how = (f"it spans only {np.ptp(log.u):.3g} PWM" if np.ptp(log.u) < MIN_RAMP_SPAN else
           f"it jumps by more than {MAX_RAMP_STEP:g} PWM in {jumps:.0%} of the samples")
    raise IdentifyError(log.source, "cannot tell the experiment: ref is constant (no steps) "
                        f"and u does not ramp ({how})",
                        "record reference steps under the P controller or a slow open-loop "
                        "PWM ramp, or pass --kind")


def _p_law(ref_c: np.ndarray, pos_c: np.ndarray, kp: float) -> np.ndarray:
    return np.clip(kp * (ref_c - pos_c), -1.0, 1.0)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of every run of True in mask."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(m))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def check_step(log: Log, pos_c: np.ndarray, kp: float, counts_per_rev: int) -> None:
    """Checks of a closed-loop step log: excitation, the P law, stalls and saturation."""
    src = log.source
    per_rad = counts_per_rev / (2.0 * math.pi)
    ref_c = log.ref * per_rad
    dref = np.diff(ref_c)
    ups = int(np.count_nonzero(dref >= STEP_MIN_COUNTS))
    downs = int(np.count_nonzero(dref <= -STEP_MIN_COUNTS))
    step_hint = (f"record a series of positive and negative reference steps of about "
                 f"{0.5 / kp:.0f} counts ({0.5 / kp / per_rad:.2f} rad at --kp {kp:g}), each "
                 "held until the wheel has settled")
    if ups == 0 and downs == 0:
        raise IdentifyError(src, "ref never changes: the log has no reference steps", step_hint)
    if ups == 0 or downs == 0:
        raise IdentifyError(src, f"ref only steps {'down' if ups == 0 else 'up'}: one "
                            "direction of motion is missing", step_hint)
    dpos = np.diff(pos_c)
    fwd = float(dpos[dpos > 0].sum())
    back = float(abs(dpos[dpos < 0].sum()))
    if min(fwd, back) < MIN_MOTION_COUNTS:
        raise IdentifyError(src, f"the wheel hardly moved ({fwd:.0f} counts forward, "
                            f"{back:.0f} back; minimum {MIN_MOTION_COUNTS}): the steps stay in "
                            "the friction dead zone or the motor was not powered", step_hint)
    law = _p_law(ref_c, pos_c, kp)
    tol = max(P_LAW_TOL, 2.0 * kp)
    dev = float(np.quantile(np.abs(log.u - law), 0.99))
    if dev > tol:
        bad = np.abs(log.u - law) > tol
        at_edge = (pos_c == pos_c.max()) | (pos_c == pos_c.min())
        if float(np.mean(at_edge[bad])) >= CLIP_FRACTION:
            top = bool(np.sum(bad & (pos_c == pos_c.max())) >= np.sum(bad & (pos_c == pos_c.min())))
            edge = float(log.pos[int(np.argmax(pos_c))] if top else log.pos[int(np.argmin(pos_c))])
            raise IdentifyError(src, f"pos is clipped: it sits at its {'maximum' if top else 'minimum'} "
                                f"{edge:.4g} rad for {np.sum(bad) * log.ts:.3g} s while u (computed "
                                "from the real position) does not match it", "log the full, "
                                "unwrapped position (32-bit count times 2 pi/counts_per_rev)")
        e = ref_c - pos_c
        m = (np.abs(log.u) < 0.95) & (e != 0)
        implied = (float(np.dot(log.u[m], e[m]) / np.dot(e[m], e[m])) if np.any(m)
                   else float("nan"))
        late = float(np.quantile(np.abs(log.u[1:] - law[:-1]), 0.99))
        if late <= tol:
            raise IdentifyError(src, "u matches kp*(ref - pos) of the previous row, not of its "
                                "own row (u logged one sample late)", "log u in the same row "
                                "as the pos and ref it was computed from")
        raise IdentifyError(src, f"u does not follow the P law u = kp*(ref - pos) with --kp "
                            f"{kp:g} PWM/count and --counts-per-rev {counts_per_rev} "
                            f"(deviation {dev:.3g} PWM; the log looks like kp = {implied:.2g})",
                            "pass the --kp and --counts-per-rev the firmware used, and record "
                            "the experiment with a plain P controller (no feedforward, no "
                            "min_duty)")
    moving = np.concatenate([[True], dpos != 0])
    for a, b in _runs((np.abs(log.u) >= STALL_DUTY) & ~moving):
        if (b - a) * log.ts >= STALL_S:
            raise IdentifyError(src, f"the wheel did not move for {(b - a) * log.ts:.3g} s from "
                                f"t = {log.t[a]:.4g} s although |u| >= {STALL_DUTY:g}: the "
                                "position is clipped or the wheel was blocked",
                                "log the full (unwrapped) position, keep the wheel free and "
                                "record the experiment again")
    sat = float(np.mean(np.abs(log.u) >= 1.0 - 1e-6))
    if sat > MAX_SATURATED_FRACTION:
        raise IdentifyError(src, f"u is saturated at +-1 in {sat:.0%} of the samples (maximum "
                            f"{MAX_SATURATED_FRACTION:.0%})", "use smaller steps or longer "
                            f"holds; with --kp {kp:g} steps above {1 / kp / per_rad:.2f} rad "
                            "saturate the motor")
