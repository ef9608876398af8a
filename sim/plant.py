"""Nonlinear plant of the two-wheel magnetic climbing robot, one controller period at a time.

Per wheel axis (all at the wheel, see :mod:`climbgen.sim.params` and docs/plant.md)::

    J_w dw/dt = K_u u - D w - tau_g - F(w),      dtheta/dt = w

* ``u`` is the averaged L298N terminal voltage in units of (Vs - Vdrop): +duty, -duty, or 0;
  ``D`` is the back-EMF + viscous damping (bridge driving or braking) or viscous only (coast).
* ``F`` is motor friction, eq. (8) of the paper, reflected through the gearbox, plus the
  rolling resistance of the magnetic wheel:
  ``F(w) = sgn(w) [Gc + (Gs - Gc) exp(-|w|/vs) + tau_rr]`` while slipping; a Karnopp stick
  phase (w = 0 exactly, theta frozen) while ``|K_u u - tau_g| <= Gs + tau_rr``.
* ``tau_g`` is the gravity load, constant for a given wall inclination and heading.

Integration: classical RK4 with ``substeps`` fixed steps per controller period.  Because the
inputs are held over a period, the right-hand side is linear with constant forcing whenever the
wheel slips in one direction faster than 40 Stribeck velocities (exp(-40) ~ 4e-18); the
``substeps`` RK4 steps of that linear system are then applied at once as a precomputed matrix
(the same numbers the substep loop would give, to rounding).  Otherwise the substeps are taken one
by one; a velocity zero crossing inside a substep is located by regula falsi on the RK4 step
length, and there the wheel either sticks (for the rest of the period: the inputs do not change)
or restarts in the direction of the driving torque.  That is at most one stick/slip transition per
substep; a stuck wheel's angle is not touched at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .params import AxisParams, RobotParams

_TWO_PI = 2.0 * math.pi
#: Quadrature levels (A, B) for count mod 4; forward motion runs 00, 10, 11, 01, 00, ...
#: (A leads B, the convention of the firmware's decoder, encoder.h)
GRAY = ((0, 0), (1, 0), (1, 1), (0, 1))
#: Above this many Stribeck velocities the Stribeck term is below 4e-18 of (Gs - Gc): neglected.
STRIBECK_CUT = 40.0


@dataclass(frozen=True, slots=True)
class BridgeInput:
    """Inputs of one L298N bridge channel, held over a controller period.

    duty: PWM compare / top, in [0, 1], averaged over the PWM period.
    in1, in2: direction inputs.  enable: the EN pin.
    Truth table: EN & in1 & !in2: +duty (Vs - Vdrop);  EN & !in1 & in2: -duty (Vs - Vdrop);
    EN & in1 == in2: brake (terminals shorted, duty ignored);  !EN: coast (open circuit).
    """

    duty: float
    in1: bool
    in2: bool
    enable: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.duty <= 1.0:  # also rejects NaN
            raise ValueError(f"BridgeInput.duty = {self.duty!r}: must be in [0, 1]")

    @staticmethod
    def signed(u: float) -> "BridgeInput":
        """Drive state applying signed duty ``u`` in [-1, 1], clipped (u = 0: 0 V, like brake)."""
        if u >= 0:
            return BridgeInput(min(u, 1.0), True, False)
        return BridgeInput(min(-u, 1.0), False, True)


@dataclass(frozen=True)
class Disturbances:
    """Which section-3.2 disturbances are on.  ``Plant(disturbances=True)`` means all of them."""

    friction: bool = True   # motor Coulomb + Stribeck + static friction, eq. (8)
    gravity: bool = True    # m g sin(inclination) cos(heading) r / n_wheels
    adhesion: bool = True   # magnetic-adhesion rolling resistance c_rr F r


def _rk4_propagator(b: float, h: float, n: int) -> tuple[float, float, float, float]:
    """n RK4 steps of theta' = w, w' = -b w + f (f constant), as theta += m01 w + m02 f, w = m11 w + m12 f."""
    hl = h * np.array([[0.0, 1.0, 0.0], [0.0, -b, 1.0], [0.0, 0.0, 0.0]])
    m1 = np.eye(3) + hl @ (np.eye(3) + hl @ (np.eye(3) / 2 + hl @ (np.eye(3) / 6 + hl / 24)))
    mn = np.linalg.matrix_power(m1, n)
    return float(mn[0, 1]), float(mn[0, 2]), float(mn[1, 1]), float(mn[1, 2])


def _rk4(theta: float, w: float, h: float, fs: float, b: float, sd: float, ivs: float,
         s: float) -> tuple[float, float]:
    """One RK4 step of w' = fs - b w - sd exp(-max(s w, 0) ivs), theta' = w."""
    x = s * w
    k1 = fs - b * w - sd * math.exp(-(x if x > 0.0 else 0.0) * ivs)
    w2 = w + 0.5 * h * k1
    x = s * w2
    k2 = fs - b * w2 - sd * math.exp(-(x if x > 0.0 else 0.0) * ivs)
    w3 = w + 0.5 * h * k2
    x = s * w3
    k3 = fs - b * w3 - sd * math.exp(-(x if x > 0.0 else 0.0) * ivs)
    w4 = w + h * k3
    x = s * w4
    k4 = fs - b * w4 - sd * math.exp(-(x if x > 0.0 else 0.0) * ivs)
    return (theta + h / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4),
            w + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))


class _Axis:
    """Per-axis constants (accelerations, i.e. torques / J_w) and state."""

    __slots__ = ("name", "p", "cuJ", "gJ", "kinJ", "dSJ", "statJ", "ivs", "cut", "has_fric",
                 "b_on", "b_off", "prop_on", "prop_off", "cnt_k", "cnt_off", "jw",
                 "theta", "omega", "stuck", "theta_prev", "cross", "u_last", "mode_last",
                 "extJ", "locked")


class Plant:
    """The robot's wheel axes; :meth:`step` advances one controller period ``ts``."""

    def __init__(self, axes: Mapping[str, AxisParams], robot: RobotParams, ts: float = 1e-3,
                 substeps: int = 20, disturbances: bool | Disturbances = True,
                 seed: int | None = None, *, initial_counts: Mapping[str, int] | None = None,
                 friction_spread: float = 0.0, stick_velocity: float = 1e-6) -> None:
        """Build the plant at rest (angle 0, speed 0, encoder at ``initial_counts``).

        disturbances: True (all on), False (all off: the plant is exactly A/(s(s+B)) in signed
            duty), or a :class:`Disturbances` selecting friction / gravity / adhesion.
        seed, friction_spread: if ``friction_spread`` > 0, each axis's friction torques
            (static, Coulomb, rolling) are scaled by an independent factor
            ``max(0, 1 + friction_spread * N(0, 1))`` drawn from ``numpy.random.default_rng(seed)``;
            with the default 0 the seed has no effect and the plant is deterministic.
        stick_velocity: Karnopp band, rad/s at the wheel: a wheel slower than this whose driving
            torque is within static friction sticks.  Zero crossings are detected exactly anyway.
        """
        if not axes:
            raise ValueError("Plant needs at least one axis")
        if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
            raise ValueError(f"ts = {ts!r}: must be > 0")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps = {substeps!r}: must be a positive int")
        if isinstance(disturbances, bool):
            dist = Disturbances(disturbances, disturbances, disturbances)
        elif isinstance(disturbances, Disturbances):
            dist = disturbances
        else:
            raise TypeError("disturbances must be a bool or a Disturbances")
        if not (math.isfinite(friction_spread) and friction_spread >= 0):
            raise ValueError("friction_spread must be >= 0")
        if not (math.isfinite(stick_velocity) and stick_velocity >= 0):
            raise ValueError("stick_velocity must be >= 0")
        initial_counts = dict(initial_counts or {})
        unknown = set(initial_counts) - set(axes)
        if unknown:
            raise KeyError(f"initial_counts for unknown axes {sorted(unknown)}")

        self.ts = float(ts)
        self.substeps = substeps
        self.disturbances = dist
        self.robot = robot
        self.params = dict(axes)
        self.stick_velocity = float(stick_velocity)
        self._h = self.ts / substeps
        self._n = 0
        rng = np.random.default_rng(seed)
        h = self._h
        self._axes: list[_Axis] = []
        self._by_name: dict[str, _Axis] = {}
        for name, p in axes.items():
            if not isinstance(p, AxisParams):
                raise TypeError(f"axis {name!r}: expected AxisParams, got {type(p).__name__}")
            ax = _Axis()
            ax.name, ax.p = name, p
            n, eta = p.gear_ratio, p.gear_efficiency
            jw = p.wheel_inertia(robot)
            if not jw > 0:
                raise ValueError(f"axis {name!r}: total wheel inertia must be > 0")
            scale = (max(0.0, 1.0 + friction_spread * float(rng.standard_normal()))
                     if friction_spread > 0 else 1.0)
            gs = eta * n * p.static_friction * scale if dist.friction else 0.0
            gc = eta * n * p.coulomb_friction * scale if dist.friction else 0.0
            rr = robot.rolling_torque * scale if dist.adhesion else 0.0
            tg = robot.gravity_torque if dist.gravity else 0.0
            ax.jw = jw
            ax.cuJ = p.duty_torque / jw
            ax.gJ = tg / jw
            ax.kinJ = (gc + rr) / jw
            ax.dSJ = (gs - gc) / jw
            ax.statJ = (gs + rr) / jw
            vs_w = p.stribeck_velocity / n
            ax.ivs = 1.0 / vs_w
            ax.has_fric = ax.statJ > 0.0 or ax.kinJ > 0.0 or ax.dSJ != 0.0
            ax.cut = max(STRIBECK_CUT * vs_w if ax.dSJ != 0.0 else 0.0, 10.0 * self.stick_velocity,
                         1e-300)
            ax.b_on = p.damping_driven / jw
            ax.b_off = p.damping_coast / jw
            # RK4 is stable for |lambda h| < 2.78; keep well inside, incl. the Stribeck slope.
            stiff = max(ax.b_on, abs(ax.dSJ) * ax.ivs)
            if stiff * h > 1.0:
                raise ValueError(
                    f"axis {name!r}: ts/substeps = {h:g} s is too long for a time constant of "
                    f"{1 / stiff:g} s; use more substeps")
            ax.prop_on = _rk4_propagator(ax.b_on, h, substeps)
            ax.prop_off = _rk4_propagator(ax.b_off, h, substeps)
            ax.cnt_k = p.counts_per_rev / _TWO_PI
            c0 = initial_counts.get(name, 0)
            if isinstance(c0, bool) or not isinstance(c0, (int, np.integer)):
                raise TypeError(f"initial_counts[{name!r}] must be an int")
            ax.cnt_off = int(c0)
            ax.theta = 0.0
            ax.omega = 0.0
            ax.stuck = False
            ax.theta_prev = 0.0
            ax.cross = None
            ax.u_last = 0.0
            ax.mode_last = 2
            ax.extJ = 0.0
            ax.locked = False
            self._axes.append(ax)
            self._by_name[name] = ax

    # ------------------------------------------------------------------ readout
    @property
    def time(self) -> float:
        """Simulated time, s (steps * ts)."""
        return self._n * self.ts

    @property
    def axes(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def angle(self, axis: str) -> float:
        """True wheel angle, rad."""
        return self._by_name[axis].theta

    def speed(self, axis: str) -> float:
        """Wheel speed, rad/s."""
        return self._by_name[axis].omega

    def counts(self, axis: str) -> int:
        """Encoder count: initial offset + floor(angle * counts_per_rev / 2 pi), unbounded."""
        ax = self._by_name[axis]
        return ax.cnt_off + math.floor(ax.theta * ax.cnt_k)

    def counter16(self, axis: str) -> int:
        """A 16-bit hardware counter: counts mod 2**16."""
        return self.counts(axis) & 0xFFFF

    def edges(self, axis: str) -> list[tuple[int, int]]:
        """Quadrature levels (a, b) after every count transition of the last step, in order."""
        ax = self._by_name[axis]
        k, off = ax.cnt_k, ax.cnt_off
        points = [ax.theta_prev] + (ax.cross or []) + [ax.theta]
        out: list[tuple[int, int]] = []
        c = off + math.floor(points[0] * k)
        for th in points[1:]:
            c1 = off + math.floor(th * k)
            d = 1 if c1 > c else -1
            while c != c1:
                c += d
                out.append(GRAY[c & 3])
        return out

    def is_stuck(self, axis: str) -> bool:
        """True while the axis is in the stick phase of static friction."""
        return self._by_name[axis].stuck

    def current(self, axis: str) -> float:
        """Motor current, A, for the bridge state of the last step (positive drives theta up)."""
        ax = self._by_name[axis]
        if ax.mode_last == 2:
            return 0.0
        p = ax.p
        v = ax.u_last * p.effective_voltage
        return (v - p.ke * p.gear_ratio * ax.omega) / p.resistance

    def set_state(self, axis: str, angle: float, speed: float) -> None:
        """Put an axis at ``angle`` (rad) and ``speed`` (rad/s); the encoder follows the angle."""
        ax = self._by_name[axis]
        if not (math.isfinite(angle) and math.isfinite(speed)):
            raise ValueError("angle and speed must be finite")
        ax.theta = float(angle)
        ax.omega = float(speed)
        ax.stuck = False
        ax.theta_prev = ax.theta
        ax.cross = None

    def set_locked(self, axis: str, locked: bool) -> None:
        """Block the wheel mechanically (fault injection): while locked it does not turn at
        all, whatever the drive (speed 0, angle frozen); unlocking releases it at rest."""
        ax = self._by_name[axis]
        ax.locked = bool(locked)
        ax.omega = 0.0
        ax.stuck = False
        ax.theta_prev = ax.theta
        ax.cross = None

    def is_locked(self, axis: str) -> bool:
        """True while :meth:`set_locked` blocks the wheel."""
        return self._by_name[axis].locked

    def set_external_torque(self, axis: str, torque_nm: float) -> None:
        """An extra constant torque at the wheel, N m, positive along +theta (fault injection:
        a heavy load; negative pulls down the wall like gravity).  It adds to the driving torque
        in the dynamics and in the stick/slip test.  0 removes it."""
        if not math.isfinite(torque_nm):
            raise ValueError("torque_nm must be finite")
        ax = self._by_name[axis]
        ax.extJ = float(torque_nm) / ax.jw

    def external_torque(self, axis: str) -> float:
        """The torque set by :meth:`set_external_torque`, N m."""
        ax = self._by_name[axis]
        return ax.extJ * ax.jw

    def integrator_constants(self, axis: str) -> dict[str, float]:
        """What the integrator uses for one axis, for a second implementation of the same plant
        (the whole-image emulation's C plant, sim/emulate): accelerations at the wheel
        (rad/s^2 per unit duty ``cu``, gravity ``g``, kinetic ``kin``, static - Coulomb ``dS``,
        break-away ``stat``), 1/Stribeck velocity ``ivs`` (s/rad), fast-path speed ``cut``
        (rad/s), damping ``b_on`` (bridge driving or braking) and ``b_off`` (coast) (1/s),
        counts per radian ``cnt_k`` and the encoder offset ``cnt_off`` (counts)."""
        ax = self._by_name[axis]
        return {"cu": ax.cuJ, "g": ax.gJ, "kin": ax.kinJ, "dS": ax.dSJ, "stat": ax.statJ,
                "ivs": ax.ivs, "cut": ax.cut, "b_on": ax.b_on, "b_off": ax.b_off,
                "cnt_k": ax.cnt_k, "cnt_off": float(ax.cnt_off)}

    # ------------------------------------------------------------------ dynamics
    def step(self, drive: Mapping[str, BridgeInput]) -> None:
        """Advance exactly one period ``ts`` with the bridge inputs held constant."""
        if len(drive) != len(self._axes):
            extra = set(drive) - set(self._by_name)
            missing = set(self._by_name) - set(drive)
            raise KeyError(f"drive must give every axis exactly once (missing {sorted(missing)}, "
                           f"unknown {sorted(extra)})")
        for ax in self._axes:
            bi = drive[ax.name]
            if not bi.enable:
                u, mode = 0.0, 2
            elif bi.in1 != bi.in2:
                u, mode = (bi.duty if bi.in1 else -bi.duty), 0
            else:
                u, mode = 0.0, 1
            ax.u_last, ax.mode_last = u, mode
            self._advance(ax, u, mode != 2)
        self._n += 1

    def _advance(self, ax: _Axis, u: float, on: bool) -> None:
        theta, w = ax.theta, ax.omega
        ax.theta_prev = theta
        ax.cross = None
        if ax.locked:                    # mechanically blocked: nothing moves
            ax.omega = 0.0
            return
        fd = ax.cuJ * u - ax.gJ + ax.extJ  # driving acceleration at w = 0 (no friction)
        m01, m02, m11, m12 = ax.prop_on if on else ax.prop_off
        if not ax.has_fric:
            w1 = m11 * w + m12 * fd
            if w * w1 >= 0.0:            # no reversal inside the period
                ax.theta = theta + m01 * w + m02 * fd
                ax.omega = w1
                return
            # Reverses once (monotone w): substep to record the turning angle for edges().
            self._slow(ax, theta, w, 1.0 if w > 0.0 else -1.0, fd, ax.b_on if on else ax.b_off)
            return
        statJ = ax.statJ
        if ax.stuck:
            if -statJ <= fd <= statJ:
                return                   # stays stuck: angle not touched
            ax.stuck = False
            s = 1.0 if fd > 0.0 else -1.0
            w = 0.0
        elif -self.stick_velocity <= w <= self.stick_velocity:
            if -statJ <= fd <= statJ:
                ax.stuck = True
                ax.omega = 0.0
                return
            s = (1.0 if w > 0.0 else -1.0) if w != 0.0 else (1.0 if fd > 0.0 else -1.0)
        else:
            s = 1.0 if w > 0.0 else -1.0
            if s * w >= ax.cut:          # fast path: constant Coulomb, linear dynamics
                f = fd - s * ax.kinJ
                w1 = m11 * w + m12 * f
                if s * w1 >= ax.cut:     # monotone in between, so valid over the whole period
                    ax.theta = theta + m01 * w + m02 * f
                    ax.omega = w1
                    return
        self._slow(ax, theta, w, s, fd, ax.b_on if on else ax.b_off)

    def _slow(self, ax: _Axis, theta: float, w: float, s: float, fd: float, b: float) -> None:
        """Substep by substep RK4 with zero-crossing location and stick/slip switching."""
        h = self._h
        hh = 0.5 * h
        h6 = h / 6.0
        exp = math.exp
        statJ, kinJ, dSJ, ivs = ax.statJ, ax.kinJ, ax.dSJ, ax.ivs
        veps = self.stick_velocity
        sticks = -statJ <= fd <= statJ
        fs = fd - s * kinJ
        sd = s * dSJ
        for _ in range(self.substeps):
            x = s * w
            k1 = fs - b * w - sd * exp(-(x if x > 0.0 else 0.0) * ivs)
            w2 = w + hh * k1
            x = s * w2
            k2 = fs - b * w2 - sd * exp(-(x if x > 0.0 else 0.0) * ivs)
            w3 = w + hh * k2
            x = s * w3
            k3 = fs - b * w3 - sd * exp(-(x if x > 0.0 else 0.0) * ivs)
            w4 = w + h * k3
            x = s * w4
            k4 = fs - b * w4 - sd * exp(-(x if x > 0.0 else 0.0) * ivs)
            wn = w + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            x = s * wn
            if x <= 0.0:
                # Velocity reaches zero inside this substep: locate it, then stick or reverse.
                tau, theta = self._crossing(theta, w, wn, h, fs, b, sd, ivs, s)
                if ax.cross is None:
                    ax.cross = [theta]
                else:
                    ax.cross.append(theta)
                if sticks:
                    ax.theta, ax.omega, ax.stuck = theta, 0.0, True
                    return
                s = 1.0 if fd > 0.0 else -1.0
                fs = fd - s * kinJ
                sd = s * dSJ
                rest = h - tau
                w = 0.0
                if rest > 0.0:
                    theta, w = _rk4(theta, 0.0, rest, fs, b, sd, ivs, s)
                    if s * w < 0.0:      # cannot happen (accelerates away); never flip twice
                        w = 0.0
                continue
            theta += h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
            w = wn
            if x < veps and sticks:      # Karnopp band
                ax.theta, ax.omega, ax.stuck = theta, 0.0, True
                return
        ax.theta, ax.omega = theta, w

    @staticmethod
    def _crossing(theta: float, w0: float, w1: float, h: float, fs: float, b: float, sd: float,
                  ivs: float, s: float) -> tuple[float, float]:
        """Step length tau in (0, h] at which the RK4 step from (theta, w0) ends at w = 0.

        Illinois regula falsi on g(tau) = s * w(tau), g(0) > 0 >= g(h).  Returns (tau, theta(tau)).
        """
        a, fa = 0.0, s * w0
        c, fc = h, s * w1
        if fc == 0.0:
            return h, _rk4(theta, w0, h, fs, b, sd, ivs, s)[0]
        tol = 1e-13 * fa
        side = 0
        t, th_t = c, None
        for _ in range(60):
            t = c - fc * (c - a) / (fc - fa)
            th_t, w_t = _rk4(theta, w0, t, fs, b, sd, ivs, s)
            ft = s * w_t
            if abs(ft) <= tol:
                break
            if ft > 0.0:
                a, fa = t, ft
                if side == -1:
                    fc *= 0.5
                side = -1
            else:
                c, fc = t, ft
                if side == 1:
                    fa *= 0.5
                side = 1
            if c - a <= 1e-15 * h:
                break
        return t, th_t
