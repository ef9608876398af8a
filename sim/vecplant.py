"""The plant of :mod:`sim.plant` for many robots at once: numpy arrays over every wheel.

:class:`VecPlant` holds M = (robots x axes) independent wheel axes and advances them all by one
controller period per :meth:`VecPlant.step`, with the physics and the integration scheme of
:class:`sim.plant.Plant` element by element: the same per-axis constants (taken from scalar
``Plant`` objects, so the parameter derivation exists once), the same decisions (stuck / Karnopp
band / fast linear period / substepped Stribeck region), the same RK4 substeps and the same
zero-crossing location (the scalar routine, called for the few wheels whose velocity crosses
zero inside a substep).  Floating-point operations are done in the scalar code's order, so the
two agree to rounding (tests/test_batch.py: within 1e-9 rad over a whole case-3 run).

Layout: element ``r * n_axes + a`` is axis ``a`` of robot ``r`` (robot-major), the layout of the
batch firmware's arrays (ports/host/host_batch.h).  Counter input only: no A/B edge lists.
Units as in :mod:`sim.plant`: rad, rad/s, signed PWM duty.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .plant import Plant, _rk4

_CONSTS = ("cuJ", "gJ", "kinJ", "dSJ", "statJ", "ivs", "cut", "b_on", "b_off", "cnt_k", "jw")


class VecPlant:
    """Many robots' wheel axes, advanced together; built from scalar plants at rest."""

    def __init__(self, plants: Sequence[Plant]) -> None:
        if not plants:
            raise ValueError("VecPlant needs at least one robot")
        first = plants[0]
        for p in plants:
            if (p.ts, p.substeps, p.stick_velocity, p.axes) != (
                    first.ts, first.substeps, first.stick_velocity, first.axes):
                raise ValueError("every robot needs the same ts, substeps, stick_velocity and axes")
        axes = [ax for p in plants for ax in p._axes]
        self.n_robots = len(plants)
        self.axis_names = first.axes
        self.n_axes = len(self.axis_names)
        self.ts = first.ts
        self.substeps = first.substeps
        self.stick_velocity = first.stick_velocity
        self._h = first._h
        c = {k: np.array([getattr(ax, k) for ax in axes], dtype=float) for k in _CONSTS}
        self.cuJ, self.gJ, self.kinJ, self.dSJ = c["cuJ"], c["gJ"], c["kinJ"], c["dSJ"]
        self.statJ, self.ivs, self.cut = c["statJ"], c["ivs"], c["cut"]
        self.b_on, self.b_off, self.cnt_k, self.jw = c["b_on"], c["b_off"], c["cnt_k"], c["jw"]
        self.has_fric = np.array([ax.has_fric for ax in axes])
        self.prop_on = np.array([ax.prop_on for ax in axes]).T.copy()     # (4, M)
        self.prop_off = np.array([ax.prop_off for ax in axes]).T.copy()
        self.cnt_off = np.array([ax.cnt_off for ax in axes], dtype=np.int64)
        self.theta = np.array([ax.theta for ax in axes], dtype=float)
        self.omega = np.array([ax.omega for ax in axes], dtype=float)
        self.stuck = np.array([ax.stuck for ax in axes])
        self.locked = np.array([ax.locked for ax in axes])
        self.extJ = np.array([ax.extJ for ax in axes], dtype=float)
        self.slow_elements = 0          # wheels that took the substepped path, all steps

    # ------------------------------------------------------------------ readout
    @property
    def size(self) -> int:
        """M: the number of wheel axes (robots x axes)."""
        return int(self.theta.size)

    def counts(self) -> np.ndarray:
        """Encoder counts of every axis (int64): offset + floor(angle * counts_per_rev / 2 pi)."""
        return self.cnt_off + np.floor(self.theta * self.cnt_k).astype(np.int64)

    def set_locked(self, mask: np.ndarray, locked: bool) -> None:
        """:meth:`Plant.set_locked` for the axes in ``mask`` (bool array of size M)."""
        self.locked[mask] = bool(locked)
        self.omega[mask] = 0.0
        self.stuck[mask] = False

    def set_external_torque(self, mask: np.ndarray, torque_nm: float) -> None:
        """:meth:`Plant.set_external_torque` (N m at the wheel) for the axes in ``mask``."""
        if not math.isfinite(torque_nm):
            raise ValueError("torque_nm must be finite")
        self.extJ[mask] = float(torque_nm) / self.jw[mask]

    # ------------------------------------------------------------------ dynamics
    @staticmethod
    def drive(compare: np.ndarray, in1: np.ndarray, in2: np.ndarray, enable: np.ndarray,
              pwm_top: int) -> tuple[np.ndarray, np.ndarray]:
        """The bridge truth table of :meth:`Plant.step`: (signed duty u, bridge on) per axis."""
        duty = compare / pwm_top
        drives = (enable != 0) & (in1 != in2)
        u = np.where(drives, np.where(in1 != 0, duty, -duty), 0.0)
        return u, enable != 0

    def step(self, u: np.ndarray, on: np.ndarray) -> None:
        """Advance one period ``ts`` with signed duty ``u`` and bridge-on flags ``on`` held."""
        theta, w = self.theta, self.omega
        free = ~self.locked
        fd = self.cuJ * u - self.gJ + self.extJ
        prop = np.where(on, self.prop_on, self.prop_off)
        m01, m02, m11, m12 = prop
        statJ = self.statJ
        within = (-statJ <= fd) & (fd <= statJ)
        fric = self.has_fric & free
        # stuck and staying stuck: nothing moves
        stuck = self.stuck & fric
        release = stuck & ~within
        # in the Karnopp band: sticks, or starts slipping
        veps = self.stick_velocity
        band = fric & ~self.stuck & (-veps <= w) & (w <= veps)
        catch = band & within
        # slipping: constant Coulomb over the period if it stays beyond the Stribeck cut
        slip = fric & ~self.stuck & ~band
        s = np.where(w > 0.0, 1.0, -1.0)
        fs = fd - s * self.kinJ
        w1 = m11 * w + m12 * fs
        lin_f = slip & (s * w >= self.cut) & (s * w1 >= self.cut)
        # no friction at all: linear unless the speed reverses inside the period
        nofric = ~self.has_fric & free
        w1n = m11 * w + m12 * fd
        lin_n = nofric & (w * w1n >= 0.0)
        slow = (release | (band & ~within) | (slip & ~lin_f) | (nofric & ~lin_n))
        # starting direction of the substepped path
        s_slow = np.where(release, np.where(fd > 0.0, 1.0, -1.0),
                          np.where(band & (w == 0.0), np.where(fd > 0.0, 1.0, -1.0), s))
        w_slow = np.where(release, 0.0, w)
        th_lin = np.where(lin_f, theta + m01 * w + m02 * fs, theta + m01 * w + m02 * fd)
        lin = lin_f | lin_n
        self.theta = np.where(lin, th_lin, theta)
        self.omega = np.where(lin_f, w1, np.where(lin_n, w1n, np.where(
            catch | self.locked, 0.0, w)))
        self.stuck = np.where(release, False, self.stuck | catch)
        idx = np.flatnonzero(slow)
        if idx.size:
            self.slow_elements += int(idx.size)
            self._slow(idx, w_slow[idx], s_slow[idx], fd[idx],
                       np.where(on[idx], self.b_on[idx], self.b_off[idx]))

    def _slow(self, idx: np.ndarray, w: np.ndarray, s: np.ndarray, fd: np.ndarray,
              b: np.ndarray) -> None:
        """:meth:`Plant._slow` for the axes ``idx``: RK4 substeps, zero crossings, sticking."""
        h = self._h
        hh = 0.5 * h
        h6 = h / 6.0
        exp = np.exp
        theta = self.theta[idx]
        statJ, kinJ, dSJ, ivs = self.statJ[idx], self.kinJ[idx], self.dSJ[idx], self.ivs[idx]
        veps = self.stick_velocity
        sticks = (-statJ <= fd) & (fd <= statJ)
        fs = fd - s * kinJ
        sd = s * dSJ
        for _ in range(self.substeps):
            x = s * w
            k1 = fs - b * w - sd * exp(-np.maximum(x, 0.0) * ivs)
            w2 = w + hh * k1
            x = s * w2
            k2 = fs - b * w2 - sd * exp(-np.maximum(x, 0.0) * ivs)
            w3 = w + hh * k2
            x = s * w3
            k3 = fs - b * w3 - sd * exp(-np.maximum(x, 0.0) * ivs)
            w4 = w + h * k3
            x = s * w4
            k4 = fs - b * w4 - sd * exp(-np.maximum(x, 0.0) * ivs)
            wn = w + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            x = s * wn
            cross = x <= 0.0
            th_new = theta + h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
            done = ~cross & (x < veps) & sticks            # Karnopp band: sticks
            if cross.any():
                for j in np.flatnonzero(cross):
                    tau, th_c = Plant._crossing(float(theta[j]), float(w[j]), float(wn[j]), h,
                                                float(fs[j]), float(b[j]), float(sd[j]),
                                                float(ivs[j]), float(s[j]))
                    th_new[j] = th_c
                    if sticks[j]:
                        done[j] = True
                        continue
                    sj = 1.0 if fd[j] > 0.0 else -1.0
                    s[j], fs[j], sd[j] = sj, fd[j] - sj * kinJ[j], sj * dSJ[j]
                    rest = h - tau
                    wj = 0.0
                    if rest > 0.0:
                        th_new[j], wj = _rk4(th_c, 0.0, rest, float(fs[j]), float(b[j]),
                                             float(sd[j]), float(ivs[j]), sj)
                        if sj * wj < 0.0:
                            wj = 0.0
                    wn[j] = wj
            theta, w = th_new, wn
            if done.any():
                fin = idx[done]
                self.theta[fin] = theta[done]
                self.omega[fin] = 0.0
                self.stuck[fin] = True
                keep = ~done
                idx, theta, w, s, fd, b = idx[keep], theta[keep], w[keep], s[keep], fd[keep], b[keep]
                statJ, kinJ, dSJ, ivs = statJ[keep], kinJ[keep], dSJ[keep], ivs[keep]
                sticks, fs, sd = sticks[keep], fs[keep], sd[keep]
                if not idx.size:
                    return
        self.theta[idx] = theta
        self.omega[idx] = w
