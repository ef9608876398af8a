"""Batch co-simulation: N robots, each the real generated C against its own plant, in lock step.

One ctypes call per tick steps every robot's firmware (``host_batch_tick`` of
ports/host/host_batch.c: per robot its own ``climbgen_t`` and HAL, the public tick API), one
:class:`climbgen.sim.vecplant.VecPlant` step advances every robot's wheels.  The sequence of a tick
is exactly that of :func:`climbgen.sim.cosim.run` (events, moves, counters in, tick, pins out, plant
step), with the same preroll, the same error definition and the same metrics
(:mod:`climbgen.sim.metrics`), accumulated per tick instead of from stored traces.  The design
(firmware) is the same for every robot; the plants differ (one
:class:`climbgen.sim.scenarios.Scenario` per robot, e.g. with plant overrides drawn by
:mod:`climbgen.sim.robust`).  Counter input only.
"""

from __future__ import annotations

import ctypes
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from climbgen.codegen import config
from climbgen.codegen.fault_data import names as fault_names

from .cosim import (PREROLL_S, _events, _targets, check_fault_axes, firmware_for,
                    make_plant)
from .harness import FORMAT_VERSION, BuildError
from .scenarios import Scenario
from .vecplant import VecPlant, require_same

#: per-axis metrics of a batch run (arrays of shape (robots, axes)), as in climbgen.sim.metrics (all
#: but u_noise_rms, which needs the whole command trace)
METRICS = ("max_abs_error_rad", "rms_error_rad", "final_error_rad", "max_abs_u",
           "saturated_fraction", "overshoot_rad", "min_position_rad", "max_abs_error_counts",
           "fault_code", "fault_detected_s")


#: The batch swaps each robot's HAL into the port's one global ``host_hal``, and a library file
#: is loaded once per process: batch runs of one process (e.g. threads of a Dask worker) take
#: turns.
_PROCESS_LOCK = threading.Lock()


class _IO(ctypes.Structure):
    _fields_ = [(name, ctypes.c_void_p) for name in (
        "counter", "compare", "in1", "in2", "enable", "position", "reference_q4",
        "desired_q4", "command_q14", "fault")]


_OUT_DTYPES = {"compare": np.uint16, "in1": np.uint8, "in2": np.uint8, "enable": np.uint8,
               "position": np.int32, "reference_q4": np.int32, "desired_q4": np.int32,
               "command_q14": np.int16, "fault": np.uint8}


class BatchFirmware:
    """``n`` robots of one generated design in caller-owned (numpy) memory."""

    def __init__(self, lib_path: Path, n: int, internals: bool = True) -> None:
        """``internals``: also read the reference and the command every tick (traces)."""
        lib = ctypes.CDLL(str(lib_path))
        vp, u8, u32 = ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint32
        for name, res, args in (
                ("host_batch_robot_bytes", u32, []), ("host_batch_init", None, [vp, u32, vp]),
                ("host_batch_tick", None, [vp, u32, vp]),
                ("host_batch_move", None, [vp, u32, u8, vp, u32, u32, vp]),
                ("host_batch_idle", None, [vp, u32, u8, vp]),
                ("host_batch_fault_clear", None, [vp, u32, u8, vp]),
                ("host_format_version", ctypes.c_uint16, []), ("host_num_axes", u8, []),
                ("host_pwm_top", ctypes.c_uint16, [])):
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args
        if lib.host_format_version() != FORMAT_VERSION:
            raise BuildError(f"{lib_path}: format version {lib.host_format_version()} "
                             f"!= {FORMAT_VERSION}")
        self.lib, self.n = lib, int(n)
        self.num_axes = int(lib.host_num_axes())
        self.pwm_top = int(lib.host_pwm_top())
        size = self.n * self.num_axes
        words = (self.n * int(lib.host_batch_robot_bytes()) + 7) // 8
        self._robots = np.zeros(max(words, 1), dtype=np.uint64)     # 8-byte aligned
        self.robots = self._robots.ctypes.data
        self.counter = np.zeros(size, dtype=np.uint16)
        self.out = {k: np.zeros(size, dtype=t) for k, t in _OUT_DTYPES.items()}
        skip = () if internals else ("reference_q4", "command_q14")
        self._io = _IO(counter=self.counter.ctypes.data,
                       **{k: None if k in skip else v.ctypes.data for k, v in self.out.items()})
        self._io_ref = ctypes.byref(self._io)
        self._vec_n = np.zeros(self.n, dtype=np.uint8)
        self._targets = np.zeros(self.n, dtype=np.int32)

    def init(self, counters: np.ndarray) -> None:
        """``climbgen_init()`` of every robot on its 16-bit ``counters`` (robot-major)."""
        self.counter[:] = counters & 0xFFFF
        self.lib.host_batch_init(self.robots, self.n, self.counter.ctypes.data)

    def tick(self, counters: np.ndarray) -> None:
        """One tick of every robot; outputs land in :attr:`out`."""
        np.bitwise_and(counters, 0xFFFF, out=self.counter, casting="unsafe")
        self.lib.host_batch_tick(self.robots, self.n, self._io_ref)

    def move(self, axis: int, targets: np.ndarray, duration: int, dwell: int,
             attempt: np.ndarray) -> np.ndarray:
        """``climbgen_move`` of ``axis`` for the robots in ``attempt``; True where queued."""
        self._targets[:] = targets
        self._vec_n[:] = attempt
        self.lib.host_batch_move(self.robots, self.n, axis, self._targets.ctypes.data,
                                 duration, dwell, self._vec_n.ctypes.data)
        return self._vec_n.astype(bool)

    def idle(self, axis: int) -> np.ndarray:
        """``climbgen_idle`` of ``axis`` per robot."""
        self.lib.host_batch_idle(self.robots, self.n, axis, self._vec_n.ctypes.data)
        return self._vec_n.astype(bool)

    def fault_clear(self, axis: int) -> None:
        """``climbgen_fault_clear`` of ``axis`` for every robot."""
        self.lib.host_batch_fault_clear(self.robots, self.n, axis, self._vec_n.ctypes.data)


@dataclass
class BatchTrace:
    """Per-tick arrays (ticks, robots, axes) of a recorded batch run (tests, small N)."""

    angle_rad: list[np.ndarray] = field(default_factory=list)
    desired_rad: list[np.ndarray] = field(default_factory=list)
    counts: list[np.ndarray] = field(default_factory=list)
    u: list[np.ndarray] = field(default_factory=list)
    cmd_q14: list[np.ndarray] = field(default_factory=list)
    desired_q4: list[np.ndarray] = field(default_factory=list)
    fault: list[np.ndarray] = field(default_factory=list)
    bridge: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in vars(self).items()}


class _Counters:
    """The encoder counters the firmware sees, with the injected encoder faults (all robots)."""

    def __init__(self, plant: VecPlant) -> None:
        self.plant = plant
        self.mode = [""] * plant.n_axes
        self.at = [np.zeros(0, dtype=np.int64)] * plant.n_axes
        self.jump = [0] * plant.n_axes

    def inject(self, axis: int, mode: str, jump: int) -> None:
        self.mode[axis], self.jump[axis] = mode, jump
        self.at[axis] = self.plant.counts()[axis::self.plant.n_axes].copy()

    def remove(self, axis: int) -> None:
        self.mode[axis] = ""

    def now(self) -> np.ndarray:
        c = self.plant.counts()
        na = self.plant.n_axes
        for a, mode in enumerate(self.mode):
            if mode == "freeze":
                c[a::na] = self.at[a]
            elif mode == "jump":
                c[a::na] += self.jump[a]
            elif mode == "reversed":
                c[a::na] = 2 * self.at[a] - c[a::na]
        return c


def run(scenarios: Sequence[Scenario], spec: config.RobotSpec, cache_dir: Path | None = None,
        feedforward: bool | None = None, plant_spec: config.RobotSpec | None = None,
        record: bool = False, progress: Callable[[int, int], None] | None = None,
        library: Path | None = None) -> tuple[dict[str, np.ndarray], BatchTrace | None]:
    """Run one robot per scenario (same moves, duration, faults; plants may differ).

    Returns the metrics as arrays of shape (robots, axes) keyed by :data:`METRICS` (fault code
    0 and detected time NaN where nothing latched), and with ``record`` the per-tick trace.
    ``progress(done_ticks, total_ticks)`` is called every 100 ticks.  ``library``: the built
    host library of this design and feedforward (default: from the build cache).
    """
    with _PROCESS_LOCK:
        return _run(scenarios, spec, cache_dir, feedforward, plant_spec, record, progress,
                    library)


def _run(scenarios: Sequence[Scenario], spec: config.RobotSpec, cache_dir: Path | None,
         feedforward: bool | None, plant_spec: config.RobotSpec | None, record: bool,
         progress: Callable[[int, int], None] | None, library: Path | None,
         ) -> tuple[dict[str, np.ndarray], BatchTrace | None]:
    if not scenarios:
        raise ValueError("batch.run needs at least one robot")
    sc0 = scenarios[0]
    require_same(scenarios, ("moves", "duration_s", "faults", "feedforward"), "robot of a batch")
    if sc0.encoder == "isr":
        raise config.ConfigError("encoder", "isr", "the batch co-simulation feeds 16-bit "
                                 "counters only (a shorted encoder needs climbgen sim)",
                                 sc0.description)
    wiring = [f for f in sc0.faults if f.at_power_up()]
    if wiring:
        raise config.ConfigError("faults.kind", wiring[0].kind, "the batch co-simulation has "
                                 "no miswired wheels (climbgen sim runs them)", sc0.description)
    names = [ax.name for ax in spec.axes]
    check_fault_axes(spec, sc0)
    ff = sc0.feedforward if feedforward is None else feedforward
    n = len(scenarios)
    if library is None or not library.exists():
        library = firmware_for(spec, ff, cache_dir)
    fw = BatchFirmware(library, n, internals=record)
    plant = VecPlant([make_plant(spec if plant_spec is None else plant_spec, sc)
                      for sc in scenarios])
    na = len(names)
    ts = spec.ts_s
    kc = np.tile([ax.counts_per_rev / (2 * math.pi) for ax in spec.axes], n)
    enc = _Counters(plant)
    fw.init(plant.counts())
    out = fw.out
    u = np.zeros(plant.size)

    def step() -> None:
        nonlocal u
        fw.tick(enc.now())
        u, on = plant.drive(out["compare"], out["in1"], out["in2"], out["enable"], fw.pwm_top)
        plant.step(u, on)

    pre = int(round(PREROLL_S / ts))
    n_ticks = int(round(sc0.duration_s / ts))
    total = pre + n_ticks
    for k in range(pre):
        step()
        if progress is not None and k % 100 == 0:
            progress(k, total)
    start_angle = plant.theta.copy()
    origin = out["position"].astype(np.int64)
    moves = [sc0.moves_for(a) for a in names]
    pending = np.zeros((na, n), dtype=np.int64)          # next move per axis and robot
    timeline = [_targets(moves[a], ts) for a in range(na)]
    events = _events(sc0, ts)
    shape = (n, na)
    max_err = np.zeros(plant.size)
    sum_sq = np.zeros(plant.size)
    err = np.zeros(plant.size)
    max_u = np.zeros(plant.size)
    sat = np.zeros(plant.size, dtype=np.int64)
    min_pos = np.full(plant.size, np.inf)
    overshoot = np.zeros(plant.size)
    fault_code = np.zeros(plant.size, dtype=np.int64)
    fault_tick = np.full(plant.size, -1, dtype=np.int64)
    trace = BatchTrace() if record else None
    prev_target = [0.0] * na
    seg_target = [None] * na
    direction = np.zeros(plant.size)
    target_now = np.zeros(plant.size)
    for k in range(n_ticks):
        for action, f in events.get(k, []):
            a = names.index(f.axis)
            mask = np.zeros(plant.size, dtype=bool)
            mask[a::na] = True
            if action == "clear":
                fw.fault_clear(a)
            elif f.kind == "stall":
                plant.set_locked(mask, action == "inject")
            elif f.kind == "tracking":
                plant.set_external_torque(mask, f.torque_nm if action == "inject" else 0.0)
            elif action == "inject":
                enc.inject(a, f.mode, f.jump_counts)
            else:
                enc.remove(a)
        for a in range(na):
            _queue(fw, a, moves[a], pending[a], origin[a::na], kc[a], ts, k, names[a], sc0)
        step()
        # per-move target for the overshoot (the nominal schedule, as climbgen.sim.metrics)
        for a in range(na):
            t = timeline[a](k)
            if seg_target[a] is None or t != seg_target[a]:
                if seg_target[a] is not None:
                    prev_target[a] = seg_target[a]
                seg_target[a] = t
                direction[a::na] = np.sign(t - prev_target[a])
                target_now[a::na] = t
        desired = (out["desired_q4"] / 16.0 + 0.5) / kc - start_angle
        angle = plant.theta - start_angle
        np.subtract(desired, angle, out=err)
        ae = np.abs(err)
        np.maximum(max_err, ae, out=max_err)
        sum_sq += err * err
        au = np.abs(u)
        np.maximum(max_u, au, out=max_u)
        sat += au >= 1.0 - 1e-9
        np.minimum(min_pos, angle, out=min_pos)
        # direction 0 (a move to where the axis already is) contributes 0
        np.maximum(overshoot, direction * (angle - target_now), out=overshoot)
        f = out["fault"]
        new = (fault_tick < 0) & (f != 0)
        if new.any():
            fault_tick[new] = k
            fault_code[new] = f[new]
        if trace is not None:
            trace.angle_rad.append(angle.reshape(shape))
            trace.desired_rad.append(desired.reshape(shape))
            trace.counts.append((out["position"] - origin).reshape(shape))
            trace.u.append(u.reshape(shape).copy())
            trace.cmd_q14.append(out["command_q14"].reshape(shape).copy())
            trace.desired_q4.append((out["desired_q4"] - 16 * origin).reshape(shape))
            trace.fault.append(out["fault"].reshape(shape).copy())
            trace.bridge.append(np.stack([out[p].reshape(shape).astype(np.int64) for p in
                                          ("compare", "in1", "in2", "enable")], axis=-1))
        if progress is not None and k % 100 == 0:
            progress(pre + k, total)
    if progress is not None:
        progress(total, total)
    rad_per_count = 1.0 / kc
    det = np.where(fault_tick >= 0, np.round(fault_tick * ts, 9), np.nan)
    m = {"max_abs_error_rad": max_err, "rms_error_rad": np.sqrt(sum_sq / n_ticks),
         "final_error_rad": err.copy(), "max_abs_u": max_u,
         "saturated_fraction": sat / n_ticks, "overshoot_rad": np.maximum(overshoot, 0.0),
         "min_position_rad": min_pos, "max_abs_error_counts": max_err / rad_per_count,
         "fault_code": fault_code, "fault_detected_s": det}
    return {k: v.reshape(shape) for k, v in m.items()}, trace


def _queue(fw: BatchFirmware, a: int, moves: tuple, pending: np.ndarray, origin: np.ndarray,
           kc: float, ts: float, k: int, axis: str, sc: Scenario) -> None:
    """Offer every robot its next moves of axis ``a``, as cosim.run does for one robot: in
    order, none before its start time, until the firmware rejects one (queue full)."""
    attempt = pending < len(moves)
    while attempt.any():
        ok = np.zeros(fw.n, dtype=bool)
        for j in np.unique(pending[attempt]):
            m = moves[int(j)]
            sel = attempt & (pending == j)
            if m.start_s is not None and k < int(round(m.start_s / ts)):
                attempt &= ~sel
                continue
            target = origin + int(round(m.target_rad * kc))
            ok |= fw.move(a, target, max(1, int(round(m.duration_s / ts))),
                          int(round(m.dwell_s / ts)), sel) & sel
        rejected = attempt & ~ok
        if rejected.any():
            # nothing queued and no fault: rejected as invalid, not "queue full"
            bad = rejected & fw.idle(a) & (fw.out["fault"][a::fw.num_axes] == 0)
            if bad.any():
                raise config.ConfigError(
                    "moves.target_rad", moves[int(pending[bad][0])].target_rad,
                    f"the firmware rejects this move of axis {axis} (at most 1048576 counts "
                    "from the previous target)", sc.description)
        pending[ok] += 1
        attempt = ok & (pending < len(moves))


def metrics_of(m: dict[str, np.ndarray], robot: int, names: Sequence[str]) -> dict[str, dict]:
    """One robot's metrics in the layout of climbgen.sim.metrics.metrics (for comparison and
    reports)."""
    out: dict[str, dict] = {}
    for a, name in enumerate(names):
        row = {k: float(m[k][robot, a]) for k in METRICS if k not in ("fault_code",
                                                                      "fault_detected_s")}
        code = int(m["fault_code"][robot, a])
        det = float(m["fault_detected_s"][robot, a])
        row.update(fault_code=code, fault_names=fault_names(code),
                   fault_detected_s=None if math.isnan(det) else det)
        out[name] = row
    return out
