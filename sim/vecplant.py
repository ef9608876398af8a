"""The plant of :mod:`climbgen.sim.plant` for many robots at once: numpy arrays over every wheel.

:class:`VecPlant` holds M = (robots x axes) independent wheel axes and advances them all by one
controller period per :meth:`VecPlant.step`, with the physics and the integration scheme of
:class:`climbgen.sim.plant.Plant` element by element: the same per-axis constants (taken from scalar
``Plant`` objects, so the parameter derivation exists once), the same decisions (stuck / Karnopp
band / fast linear period / substepped Stribeck region), the same RK4 substeps and the same
zero-crossing location (the scalar routine, called for the few wheels whose velocity crosses
zero inside a substep).  Floating-point operations are done in the scalar code's order, so the
two agree to rounding (tests/test_batch.py: within 1e-9 rad over a whole case-3 run).

Layout: element ``r * n_axes + a`` is axis ``a`` of robot ``r`` (robot-major), the layout of the
batch firmware's arrays (ports/host/host_batch.h).  Counter input only: no A/B edge lists.
Units as in :mod:`climbgen.sim.plant`: rad, rad/s, signed PWM duty.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .plant import Plant, _rk4

_CONSTS = ("cuJ", "gJ", "kinJ", "dSJ", "statJ", "ivs", "cut", "b_on", "b_off", "cnt_k", "jw")


def require_same(items: Sequence[object], fields: tuple[str, ...], what: str) -> None:
    """ValueError unless every one of ``items`` has the first one's values of ``fields``
    (attribute names): the members of a batch differ only in what the batch varies."""
    first = tuple(getattr(items[0], f) for f in fields)
    if any(tuple(getattr(x, f) for f in fields) != first for x in items):
        raise ValueError(f"every {what} needs the same {', '.join(fields)}")


class VecPlant:
    """Many robots' wheel axes, advanced together; built from scalar plants at rest."""

    def __init__(self, plants: Sequence[Plant]) -> None:
        if not plants:
            raise ValueError("VecPlant needs at least one robot")
        require_same(plants, ("ts", "substeps", "stick_velocity", "axes"), "robot")
        first = plants[0]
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
        self._ext_any = bool(self.extJ.any())
        self._locked_any = bool(self.locked.any())
        self._all_fric = bool(self.has_fric.all())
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
        self._locked_any = bool(self.locked.any())

    def set_external_torque(self, mask: np.ndarray, torque_nm: float) -> None:
        """:meth:`Plant.set_external_torque` (N m at the wheel) for the axes in ``mask``."""
        if not math.isfinite(torque_nm):
            raise ValueError("torque_nm must be finite")
        self.extJ[mask] = float(torque_nm) / self.jw[mask]
        self._ext_any = bool(self.extJ.any())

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
        fd = self.cuJ * u
        fd -= self.gJ
        if self._ext_any:
            fd += self.extJ
        if on.all():
            m01, m02, m11, m12 = self.prop_on
        else:
            m01, m02, m11, m12 = np.where(on, self.prop_on, self.prop_off)
        within = np.abs(fd) <= self.statJ            # -statJ <= fd <= statJ
        stuck = self.stuck
        band = np.abs(w) <= self.stick_velocity
        band &= ~stuck                               # Karnopp band: sticks or starts slipping
        held = stuck | band
        s = np.where(w > 0.0, 1.0, -1.0)
        fs = fd - s * self.kinJ
        w1 = m11 * w + m12 * fs
        sw = s * w
        # slipping: constant Coulomb over the period if it stays beyond the Stribeck cut
        lin = (sw >= self.cut) & (s * w1 >= self.cut)
        lin &= ~held
        slow = ~within & held
        slow |= ~held & ~lin
        catch = band & within
        free = None
        if self._locked_any or not self._all_fric:
            free = ~self.locked
            fric = self.has_fric & free
            lin &= fric
            slow &= fric
            catch &= fric
            # no friction at all: linear unless the speed reverses inside the period
            nofric = ~self.has_fric & free
            w1n = m11 * w + m12 * fd
            lin_n = nofric & (w * w1n >= 0.0)
            slow |= nofric & ~lin_n
            w1 = np.where(lin_n, w1n, w1)
            fs = np.where(lin_n, fd, fs)
            lin |= lin_n
        idx = np.flatnonzero(slow)
        if idx.size:
            self.slow_elements += int(idx.size)
            fd_s, w_s = fd[idx], w[idx]
            release = stuck[idx]
            restart = release | (w_s == 0.0)         # starts in the direction of the drive
            s_s = np.where(restart, np.where(fd_s > 0.0, 1.0, -1.0), s[idx])
            w_s = np.where(release, 0.0, w_s)
            b = self.b_on[idx] if free is None and on.all() else \
                np.where(on[idx], self.b_on[idx], self.b_off[idx])
        self.theta = np.where(lin, theta + m01 * w + m02 * fs, theta)
        omega = np.where(lin, w1, w)
        omega[catch] = 0.0
        if free is not None:
            omega[self.locked] = 0.0
        self.omega = omega
        self.stuck = (stuck & within) | catch
        if idx.size:
            self.stuck[idx] = False
            self._slow(idx, w_s, s_s, fd_s, b)

    def _slow(self, idx: np.ndarray, w: np.ndarray, s: np.ndarray, fd: np.ndarray,
              b: np.ndarray) -> None:
        """:meth:`Plant._slow` for the axes ``idx``: RK4 substeps, zero crossings, sticking.

        The Stribeck factor exp(-max(s w, 0) / vs) is computed as exp(min(w * c, 0)) with
        c = -s / vs: the same number (s = +-1 and the negation are exact)."""
        h = self._h
        hh = 0.5 * h
        h6 = h / 6.0
        exp, minimum = np.exp, np.minimum
        theta = self.theta[idx]
        statJ, kinJ, dSJ, ivs = self.statJ[idx], self.kinJ[idx], self.dSJ[idx], self.ivs[idx]
        veps = self.stick_velocity
        sticks = np.abs(fd) <= statJ
        any_sticks = bool(sticks.any())
        fs = fd - s * kinJ
        sd = s * dSJ
        c = s * -ivs

        def accel(wx: np.ndarray) -> np.ndarray:
            e = wx * c
            minimum(e, 0.0, out=e)
            exp(e, out=e)
            e *= sd
            k = b * wx
            np.subtract(fs, k, out=k)
            k -= e
            return k

        for _ in range(self.substeps):
            k1 = accel(w)
            w2 = hh * k1
            w2 += w
            k2 = accel(w2)
            w3 = hh * k2
            w3 += w
            k3 = accel(w3)
            w4 = h * k3
            w4 += w
            k4 = accel(w4)
            k2 *= 2.0
            k2 += k1
            k3 *= 2.0
            k2 += k3
            k2 += k4
            k2 *= h6
            wn = w + k2                               # w + h6 * (k1 + 2 k2 + 2 k3 + k4)
            x = s * wn
            cross = x <= 0.0
            w2 *= 2.0
            w2 += w
            w3 *= 2.0
            w2 += w3
            w2 += w4
            w2 *= h6
            th_new = theta + w2                       # theta + h6 * (w + 2 w2 + 2 w3 + w4)
            done = (x < veps) & sticks if any_sticks else None   # Karnopp band: sticks
            if cross.any():
                if done is None:
                    done = np.zeros(idx.size, dtype=bool)
                done &= ~cross
                for j in np.flatnonzero(cross):
                    tau, th_c = Plant._crossing(float(theta[j]), float(w[j]), float(wn[j]), h,
                                                float(fs[j]), float(b[j]), float(sd[j]),
                                                float(ivs[j]), float(s[j]))
                    th_new[j] = th_c
                    if sticks[j]:
                        done[j] = True
                        continue
                    sj = 1.0 if fd[j] > 0.0 else -1.0
                    s[j], fs[j], sd[j], c[j] = sj, fd[j] - sj * kinJ[j], sj * dSJ[j], sj * -ivs[j]
                    rest = h - tau
                    wj = 0.0
                    if rest > 0.0:
                        th_new[j], wj = _rk4(th_c, 0.0, rest, float(fs[j]), float(b[j]),
                                             float(sd[j]), float(ivs[j]), sj)
                        if sj * wj < 0.0:
                            wj = 0.0
                    wn[j] = wj
            theta, w = th_new, wn
            if done is not None and done.any():
                fin = idx[done]
                self.theta[fin] = theta[done]
                self.omega[fin] = 0.0
                self.stuck[fin] = True
                keep = ~done
                idx, theta, w, s = idx[keep], theta[keep], w[keep], s[keep]
                fd, b = fd[keep], b[keep]
                statJ, kinJ, dSJ, ivs = statJ[keep], kinJ[keep], dSJ[keep], ivs[keep]
                sticks, fs, sd, c = sticks[keep], fs[keep], sd[keep], c[keep]
                any_sticks = bool(sticks.any())
                if not idx.size:
                    return
        self.theta[idx] = theta
        self.omega[idx] = w
