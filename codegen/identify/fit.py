"""Fit A and B of the reduced model to closed-loop step logs (section 3.4, second experiment).

As in the paper, the identification experiment itself is simulated: the same P controller
(``kp``, the same encoder quantization, the same reference samples, saturation at +-1) closing
the loop around the reduced plant ``A/(s(s+B))`` with the static-friction dead zone
(:mod:`climbgen.codegen.models.reduced_plant`), and the parameters are chosen by nonlinear least
squares (``scipy.optimize.least_squares``, trust-region reflective) to minimise the sum of squared
differences between simulated and measured position over every sample of every log.

Parameters (see :class:`_Params`): ``ln A``, ``ln B``; the friction (PWM) per direction -- the
static friction itself when nothing is known about it (used at rest and in motion, the paper's
model), or, when a ramp log or ``--static-friction`` gives the static friction, the friction of
the *moving* wheel (Stribeck: a wheel that has broken away needs less than its breakaway
torque; using the static value in motion biases B by up to 10 % on such wheels); and one
encoder phase per log (where inside its first count the wheel started).

* Start: a linear regression of the measured acceleration on ``u``, ``sgn(speed)`` and speed
  (Savitzky-Golay derivatives of the position) gives A, B, F; the friction is also bounded
  from below by where the wheel came to rest (``|kp e| <= F``).  The simulated loop's cost is
  rugged (quantization, stick-slip), so A and B scaled together (``START_SCALES``), both
  friction guesses and two phases are ranked by cost and the best ``N_STARTS`` are optimized.
* The Jacobian is taken by forward differences with steps (``JAC_STEP``) large enough to
  average over the count quantization inside the simulated loop, which makes the cost
  piecewise constant on a fine scale.
* 95 % confidence intervals from the Jacobian J at the optimum (central differences) and the
  residuals: the cluster-robust covariance :func:`cluster_covariance` with one cluster per
  step response, and Student's t with (steps - 1) degrees of freedom.  The textbook
  ``s^2 (J^T J)^-1`` assumes independent residuals; samples at 1 kHz are far from independent
  (model error, process noise, the resting offset inside the friction dead zone) and its
  intervals come out about ten times too narrow.  The intervals cover noise and step-to-step
  variation, not systematic model error (an electrical lag tau_e biases A and B by about
  ``-B tau_e``).

Any log with at least two step responses (one up, one down) is fitted.  A fit is refused
(:class:`IdentifyError`, see :func:`_judge`) only when the model is wrong for the log -- the
friction dead zone ``F/kp`` is narrower than ``MIN_DEADZONE_COUNTS`` or the fit does not
reproduce the logs (``MAX_NRMSE``) -- or when a parameter is not determined: A or B on a search
bound, two starts ending in different optima of nearly the same cost, or a 95 % interval wider
than ``REFUSE_REL_CI`` (A, B) or ``REFUSE_FRICTION_CI`` (a fitted static friction).  Intervals
wider than ``WARN_REL_CI`` / ``WARN_FRICTION_CI`` are accepted with a warning
(:attr:`FitResult.warnings`) that says which experiment narrows them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import stats
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from .errors import IdentifyError
from .logs import STEP_MIN_COUNTS, Log
from ..models.reduced_plant import ReducedPlant, closed_loop

#: Largest normalised RMS error, RMS(residual) / RMS(pos - mean(pos)), of an accepted fit.
MAX_NRMSE = 0.05
#: Fewest step responses fitted (one up and one down); fewer steps only widen the intervals
#: (Student's t with steps - 1 degrees of freedom: 12.7 at 2 steps, 2.57 at 6, 2.36 at 8).
MIN_STEPS = 2
#: A parameter is not determined -- the fit is refused -- when its 95 % half-width is at least
#: this fraction of the estimate (A, B: the interval spans a factor of three or more) ...
REFUSE_REL_CI = 0.5
#: ... or, for a fitted static friction, at least this many PWM (the interval is wider than
#: the whole range of plausible friction values).
REFUSE_FRICTION_CI = 0.05
#: Intervals wider than these are accepted with a warning: A, B relative; friction in PWM.
WARN_REL_CI = 0.05
WARN_FRICTION_CI = 0.01
#: The P loop's friction dead zone F/kp must span this many counts when F >= the next value.
MIN_DEADZONE_COUNTS = 3.0
DEADZONE_MIN_FRICTION = 0.02
#: Two optima whose costs differ by less than this ratio must have overlapping intervals.
UNIQUE_COST_RATIO = 0.2
#: ... unless they agree within this fraction anyway.
UNIQUE_MIN_REL = 0.01
#: |corr(A, B)| above which only A/B is known.
RATIO_ONLY_CORR = 0.99
#: Parameter bounds of the search: A (rad/s^2 per PWM), B (1/s), F (PWM).
A_BOUNDS = (0.1, 1e5)
B_BOUNDS = (1e-3, 1e3)
F_BOUNDS = (0.0, 0.5)
#: Finite-difference steps: ln A, ln B, friction (PWM), encoder phase (counts).
JAC_STEP = (2e-3, 2e-3, 5e-4, 0.05)
#: Starting points: the regression's A and B times each scale (their ratio, the top speed,
#: is well determined; their common scale less so), with the regression's and the resting
#: friction; the N_STARTS best by cost are optimized and the best optimum is kept.
START_SCALES = (0.6, 1.0, 1.6)
START_PHASES = (-0.25, 0.25)
N_STARTS = 2
#: Shortest step response taken as its own cluster of the covariance, s.
MIN_BLOCK_S = 0.1
#: Savitzky-Golay window for the starting regression, s.
SMOOTH_S = 0.031
#: Largest number of samples fitted.  Longer logs are fitted on ``N_WINDOWS`` windows of whole
#: step responses spread evenly over them (:func:`select`; each window starts at a step with
#: the wheel at rest and gets its own encoder phase); the rest only passes the log checks.
MAX_FIT_SAMPLES = 40_000
N_WINDOWS = 4
#: Fits of at least this many samples report their progress.
PROGRESS_SAMPLES = 20_000
#: A window starts at a step before which the wheel rested this long, s.
WINDOW_REST_S = 0.05
#: Simulated samples (8 bytes each) a fit keeps to answer a point it is asked for again.
SIM_MEMO_SAMPLES = 2_000_000


@dataclass(frozen=True)
class StepData:
    """One validated step log in counts: reference (float) and measured position (whole)."""

    log: Log
    ref_c: np.ndarray
    pos_c: np.ndarray


@dataclass
class FitResult:
    """Estimates, 95 % confidence half-widths and fit quality.

    Attributes:
        plant: the estimated reduced model (A rad/s^2 per PWM, B 1/s, the static friction
            fs_pos/fs_neg and the moving wheel's friction fc_pos/fc_neg used, PWM).
        ci: 95 % half-widths keyed 'A', 'B', and 'f_pos', 'f_neg' (friction fitted) or
            'fc_pos', 'fc_neg' (moving friction fitted), PWM.
        friction_source: 'ramp', 'given' or 'fitted'.
        kinetic: 'fitted', 'kinetic' or 'static' (see :class:`_Params`).
        rms_counts, rms_rad: RMS of simulated minus measured position.
        r2: 1 - SSR/SST.  nrmse: RMS(residual)/RMS(pos - mean).
        n: samples used.  steps: step responses (clusters of the covariance).
        corr_ab: correlation of the A and B estimates.  nfev: simulations of one log the
            fit asked for (a point asked for again is taken from memory, counted again).
        sims: simulated position (counts) per log, for plots.
        names: the physical parameters of the search vector (phases follow them).
        jacobian, residual: at the optimum (counts), for diagnostics.
        optima: (cost, search vector) of every optimized start.
        warnings: wide intervals and what narrows them (one line each), set by the judgement.
        used: (samples used, samples in the logs) when a large log was fitted on a selection.
        fitted: the step data actually fitted (the logs, or their windows), one per sim.
    """

    plant: ReducedPlant
    ci: dict[str, float]
    friction_source: str
    kinetic: str
    rms_counts: float
    rms_rad: float
    r2: float
    nrmse: float
    n: int
    steps: int
    corr_ab: float
    nfev: int
    sims: list[np.ndarray] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    jacobian: np.ndarray | None = None
    residual: np.ndarray | None = None
    optima: list[tuple[float, np.ndarray]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    used: tuple[int, int] | None = None
    fitted: list[StepData] = field(default_factory=list)


def _rest_starts(d: StepData) -> np.ndarray:
    """Sample indices of the reference steps before which the wheel rested WINDOW_REST_S."""
    steps = np.flatnonzero(np.abs(np.diff(d.ref_c)) >= STEP_MIN_COUNTS) + 1
    rest = max(1, int(round(WINDOW_REST_S / d.log.ts)))
    moved = np.concatenate([[0], np.cumsum(np.diff(d.pos_c) != 0)])
    ok = (steps >= rest) & (moved[steps - 1] == moved[np.maximum(steps - rest, 0)])
    return steps[ok]


def _window(d: StepData, a: int, b: int) -> StepData:
    log = d.log
    part = Log(source=log.source, t=log.t[a:b], ref=log.ref[a:b], pos=log.pos[a:b],
               u=log.u[a:b], ts=log.ts)
    return StepData(log=part, ref_c=d.ref_c[a:b], pos_c=d.pos_c[a:b])


def select(data: list[StepData], max_samples: int | None = None,
           n_windows: int | None = None) -> list[StepData]:
    """The step logs to fit: all of them if they hold at most ``max_samples`` samples, else
    ``n_windows`` windows per log (its share of ``max_samples``), spread evenly, each running
    from a step with the wheel at rest to the end of a later step response."""
    max_samples = MAX_FIT_SAMPLES if max_samples is None else max_samples
    n_windows = N_WINDOWS if n_windows is None else n_windows
    total = sum(len(d.pos_c) for d in data)
    if total <= max_samples:
        return data
    out: list[StepData] = []
    for d in data:
        n = len(d.pos_c)
        budget = max(1, max_samples * n // total)
        seg = budget // n_windows
        starts = _rest_starts(d)
        bounds = np.flatnonzero(np.abs(np.diff(d.ref_c)) >= STEP_MIN_COUNTS) + 1
        if n <= budget or starts.size == 0 or seg < 2:
            out.append(_window(d, 0, min(n, budget)))
            continue
        last_end = 0
        for j in range(n_windows):
            target = (n - seg) * j // max(n_windows - 1, 1)
            later = starts[starts >= max(target, last_end)]
            if later.size == 0:
                break
            a = int(later[0])
            inside = bounds[(bounds > a) & (bounds <= a + seg)]
            b = n if a + seg >= n else int(inside[-1]) if inside.size else a + seg
            out.append(_window(d, a, b))
            last_end = b
    return out


def _resting_friction(data: list[StepData], kp: float) -> float:
    """Friction implied by where the wheel came to rest: kp * the largest resting error, PWM.

    Under the P controller a wheel at rest has ``|kp e| <= F``, so the largest error at the end
    of a step response is a (tight) lower bound of F.
    """
    worst = 0.0
    for d in data:
        ends = np.flatnonzero(np.abs(np.diff(d.ref_c)) >= STEP_MIN_COUNTS).tolist() + \
            [len(d.pos_c) - 1]
        for k in ends:
            lo = max(0, k - int(round(0.05 / d.log.ts)))
            if np.ptp(d.pos_c[lo:k + 1]) == 0:  # at rest for the last 50 ms
                worst = max(worst, abs(float(d.ref_c[k] - d.pos_c[k])))
    return min(kp * worst, F_BOUNDS[1])


def _regression_start(data: list[StepData], counts_per_rev: int) -> tuple[float, float, float]:
    """(A, B, F) from a linear regression of acceleration; Table 1's left motor if it fails."""
    rows_x, rows_y = [], []
    for d in data:
        ts = d.log.ts
        win = max(7, int(round(SMOOTH_S / ts)) | 1)
        if len(d.pos_c) <= win:
            continue
        v = savgol_filter(d.pos_c, win, 3, deriv=1, delta=ts)
        a = savgol_filter(d.pos_c, win, 3, deriv=2, delta=ts)
        m = np.abs(v) > 2.0 / (win * ts)
        rows_x.append(np.column_stack([d.log.u[m], -np.sign(v[m]), -v[m]]))
        rows_y.append(a[m])
    per_rad = counts_per_rev / (2.0 * math.pi)
    if rows_x:
        x = np.vstack(rows_x)
        y = np.concatenate(rows_y)
        if len(y) >= 10:
            (k, kf, b), *_ = np.linalg.lstsq(x, y, rcond=None)
            if k > 0 and b > 0:
                a_est = float(k) / per_rad
                return (min(max(a_est, A_BOUNDS[0] * 10), A_BOUNDS[1] / 10),
                        min(max(float(b), B_BOUNDS[0] * 10), B_BOUNDS[1] / 10),
                        min(max(float(kf / k), 0.0), 0.3))
    return 159.0, 11.0, 0.06


def step_blocks(data: list[StepData]) -> list[tuple[int, int]]:
    """[start, end) of every step response in the concatenated residual vector.

    A block starts at every reference step (``|delta ref| >= STEP_MIN_COUNTS``) and at every log;
    the rest before a log's first step belongs to that step, and blocks shorter than
    ``MIN_BLOCK_S`` are merged into the one before.
    """
    blocks: list[tuple[int, int]] = []
    offset = 0
    for d in data:
        n = len(d.pos_c)
        starts = (np.flatnonzero(np.abs(np.diff(d.ref_c)) >= STEP_MIN_COUNTS) + 1).tolist()
        edges = [0] + [k for k in starts if k > 0] + [n]
        merged = [edges[0]]
        min_len = max(1, int(round(MIN_BLOCK_S / d.log.ts)))
        for k in edges[1:-1]:
            if k - merged[-1] >= min_len:
                merged.append(k)
        if len(merged) > 1 and n - merged[-1] < min_len:
            merged.pop()
        if len(merged) > 1 and merged[1] - merged[0] > 0 and starts and merged[1] <= starts[0]:
            merged.pop(1)
        merged.append(n)
        blocks += [(offset + a, offset + b) for a, b in zip(merged[:-1], merged[1:])]
        offset += n
    return blocks


def cluster_covariance(j: np.ndarray, r: np.ndarray, blocks: list[tuple[int, int]]) -> np.ndarray:
    """Cluster-robust covariance of least-squares estimates, one cluster per step response.

    ``H^-1 (sum_s G_s G_s^T) H^-1 * m/(m-1) * (N-1)/(N-p)`` with ``H = J^T J`` and
    ``G_s = sum_{t in s} J_t r_t`` (the CR1 estimator): residuals may be correlated in any way
    inside a step response (model error, process noise, the resting offset in the friction
    dead zone) but steps are taken as independent experiments.
    """
    n, p = j.shape
    g = j * r[:, None]
    sums = np.array([g[a:b].sum(axis=0) for a, b in blocks])
    m = len(blocks)
    h_inv = np.linalg.inv(j.T @ j)
    return h_inv @ (sums.T @ sums) @ h_inv * (m / (m - 1.0)) * ((n - 1.0) / (n - p))


class _Params:
    """The search vector x = [ln A, ln B] + friction terms (PWM) + one encoder phase per log.

    The phase (counts, in [-0.5, 0.5]) is where inside its first count the wheel started: the
    simulated encoder's edges sit half a count either side of ``pos[0] + phase``.  With a large
    kp a systematic half-count offset is worth a large part of the friction, so it is fitted.

    Modes: 'fitted' (static friction unknown: x adds f_pos, f_neg, each used at rest and in
    motion, the paper's model per direction), 'kinetic' (static friction known: x adds the
    friction of the moving wheel fc_pos, fc_neg), 'static' (static friction known and used in
    motion too, the paper's model).
    """

    def __init__(self, mode: str, friction: tuple[float, float] | None, n_logs: int) -> None:
        self.mode = mode
        self.n_logs = n_logs
        self.friction = friction or (0.0, 0.0)
        extra = {"fitted": ["f_pos", "f_neg"], "kinetic": ["fc_pos", "fc_neg"],
                 "static": []}[mode]
        self.names = ["A", "B", *extra]
        self.first_phase = len(self.names)
        ph = n_logs
        self.lo = ([math.log(A_BOUNDS[0]), math.log(B_BOUNDS[0])] + [F_BOUNDS[0]] * len(extra)
                   + [-0.5] * ph)
        self.hi = ([math.log(A_BOUNDS[1]), math.log(B_BOUNDS[1])] + [F_BOUNDS[1]] * len(extra)
                   + [0.5] * ph)
        self.steps = [JAC_STEP[0], JAC_STEP[1]] + [JAC_STEP[2]] * len(extra) + [JAC_STEP[3]] * ph
        self.scale = [1.0, 1.0] + [0.01] * len(extra) + [0.1] * ph

    def start(self, a: float, b: float, f: float, phase: float = 0.0) -> np.ndarray:
        """Starting vector from A, B, friction and one encoder phase for every log."""
        x = [math.log(a), math.log(b)]
        if self.mode == "fitted":
            x += [f, f]
        elif self.mode == "kinetic":
            x += [min(f, self.friction[0]), min(f, self.friction[1])]
        x += [phase] * self.n_logs
        return np.clip(np.array(x), np.array(self.lo), np.array(self.hi))

    def plant(self, x: np.ndarray) -> ReducedPlant:
        """The reduced plant for a search vector."""
        a, b = math.exp(x[0]), math.exp(x[1])
        if self.mode == "fitted":
            return ReducedPlant.paper(a, b, float(x[2]), float(x[3]))
        fp, fn = self.friction
        if self.mode == "kinetic":
            return ReducedPlant(a, b, fp, fn, float(x[2]), float(x[3]))
        return ReducedPlant.paper(a, b, fp, fn)


def fit(data: list[StepData], kp: float, counts_per_rev: int,
        friction: tuple[float, float] | None, friction_source: str,
        kinetic: str = "fit", judge: bool = True,
        progress: Callable[[str], None] | None = None) -> FitResult:
    """Fit the reduced model to the step logs.

    Args:
        data: validated step logs.
        kp: P gain of the experiment, PWM per count.
        counts_per_rev: encoder counts per wheel revolution.
        friction: (fs_pos, fs_neg) static friction in PWM if known, else None to fit it per
            direction (each value used at rest and in motion).
        friction_source: 'ramp' or 'given' (ignored when friction is None).
        kinetic: with known static friction, 'fit' fits the moving wheel's friction per
            direction; 'static' uses the static friction in motion too (the paper's model).
        judge: refuse a poor or ill-determined fit (False only for diagnostics).
        progress: called with one line per stage (long logs: the selection, each start).

    Raises:
        IdentifyError: the fit is poor, a parameter is not determined, or it hit a bound.
    """
    if friction is None:
        mode = "fitted"
    elif kinetic == "fit" and max(friction) > 0:
        mode = "kinetic"
    else:
        mode = "static"
    total = sum(len(d.pos_c) for d in data)
    data = select(data)
    used = sum(len(d.pos_c) for d in data)
    say = progress or (lambda line: None)
    if used < total:
        say(f"fitting {used} of {total} samples: {len(data)} windows of whole step responses "
            f"spread over the log{'s' if len({d.log.source for d in data}) > 1 else ''}")
    par = _Params(mode, friction, len(data))
    a0, b0, f0 = _regression_start(data, counts_per_rev)

    runs = [0]
    # The optimizer asks for the same point more than once (the Jacobian at the point it just
    # evaluated, each start of the grid it was ranked by, the forward differences at the optimum
    # again in the central ones): the latest simulations, up to SIM_MEMO_SAMPLES samples, are
    # kept, keyed by the log and the search vector's bits.
    memo: dict[tuple[int, bytes], np.ndarray] = {}
    held = [0]

    def sim_one(x: np.ndarray, i: int) -> np.ndarray:
        runs[0] += 1          # nfev counts the simulations the fit asked for
        key = (i, np.asarray(x, dtype=float).tobytes())
        sim = memo.pop(key, None)
        if sim is None:
            d = data[i]
            sim = closed_loop(par.plant(x), d.ref_c, d.pos_c[0] + x[par.first_phase + i], kp,
                              counts_per_rev, d.log.ts)[0]
            held[0] += len(sim)
            while memo and held[0] > SIM_MEMO_SAMPLES:
                held[0] -= len(memo.pop(next(iter(memo))))
        memo[key] = sim
        return sim

    def simulate(x: np.ndarray) -> list[np.ndarray]:
        return [sim_one(x, i) for i in range(len(data))]

    meas = np.concatenate([d.pos_c for d in data])
    cuts = np.cumsum([0] + [len(d.pos_c) for d in data])

    def residual(x: np.ndarray) -> np.ndarray:
        return np.concatenate(simulate(x)) - meas

    def jac(x: np.ndarray, central: bool = False) -> np.ndarray:
        r0 = None if central else residual(x)
        cols = []
        for k, h in enumerate(par.steps):
            e = np.zeros_like(x)
            e[k] = h
            if k >= par.first_phase:  # a phase moves one log only
                i = k - par.first_phase
                a, b = cuts[i], cuts[i + 1]
                col = np.zeros(len(meas))
                if central:
                    col[a:b] = (sim_one(x + e, i) - sim_one(x - e, i)) / (2 * h)
                else:
                    assert r0 is not None
                    col[a:b] = (sim_one(x + e, i) - meas[a:b] - r0[a:b]) / h
                cols.append(col)
            elif central:
                cols.append((residual(x + e) - residual(x - e)) / (2 * h))
            else:
                cols.append((residual(x + e) - r0) / h)
        return np.column_stack(cols)

    f_rest = _resting_friction(data, kp)
    grid: list[np.ndarray] = []
    for g in START_SCALES:
        for f in sorted({round(f0, 6), round(f_rest, 6)}):
            for ph in START_PHASES:
                x0 = par.start(a0 * g, b0 * g, f, ph)
                if not any(np.array_equal(x0, y) for y in grid):  # friction known: fewer
                    grid.append(x0)
    costs = [float(np.sum(residual(x0) ** 2)) for x0 in grid]
    order = np.argsort(costs, kind="stable")[:N_STARTS]
    res = None
    optima: list[tuple[float, np.ndarray]] = []
    for n_start, i in enumerate(order.tolist(), start=1):
        if used >= PROGRESS_SAMPLES:
            say(f"fit: optimizing start {n_start} of {len(order)} ({runs[0]} simulations so far)")
        trial = least_squares(residual, grid[i], jac=lambda x: jac(x), bounds=(par.lo, par.hi),
                              x_scale=np.array(par.scale), method="trf", xtol=1e-6, ftol=1e-8,
                              max_nfev=100)
        optima.append((float(trial.cost), trial.x.copy()))
        if res is None or trial.cost < res.cost:
            res = trial
    assert res is not None
    x = res.x
    r = res.fun
    n, p = len(r), len(x)
    ssr = float(r @ r)
    centred = np.concatenate([d.pos_c - d.pos_c.mean() for d in data])
    sst = float(centred @ centred)
    rms_counts = math.sqrt(ssr / n)
    nrmse = rms_counts / math.sqrt(sst / n) if sst > 0 else math.inf
    per_rad = counts_per_rev / (2.0 * math.pi)
    blocks = step_blocks(data)
    m = len(blocks)
    j = jac(x, central=True)
    try:
        cov = cluster_covariance(j, r, blocks) if m >= MIN_STEPS else np.full((p, p), np.inf)
    except np.linalg.LinAlgError:
        cov = np.full((p, p), np.inf)
    tq = float(stats.t.ppf(0.975, max(m - 1, 1)))
    sd = np.sqrt(np.abs(np.diag(cov)))
    est = par.plant(x)
    ci = {"A": tq * sd[0] * est.A, "B": tq * sd[1] * est.B}
    for i, name in enumerate(par.names[2:], start=2):
        ci[name] = tq * sd[i]
    denom = math.sqrt(abs(cov[0, 0] * cov[1, 1]))
    corr = float(cov[0, 1] / denom) if denom > 0 and math.isfinite(denom) else 1.0
    result = FitResult(plant=est, ci=ci,
                       friction_source="fitted" if mode == "fitted" else friction_source,
                       kinetic=mode, rms_counts=rms_counts, rms_rad=rms_counts / per_rad,
                       r2=1.0 - ssr / sst if sst > 0 else -math.inf, nrmse=nrmse, n=n, steps=m,
                       corr_ab=corr, nfev=0, sims=simulate(x), names=par.names, optima=optima,
                       jacobian=j, residual=r,
                       used=(used, total) if used < total else None, fitted=data)
    result.nfev = runs[0]
    if judge:
        _judge(result, data, x, par, kp, counts_per_rev)
    return result


def settling_time(a: float, b: float, kp: float, counts_per_rev: int) -> float:
    """4 / |slowest real part| of the P loop s^2 + B s + A kp counts_per_rev/(2 pi), s."""
    k = a * kp * counts_per_rev / (2.0 * math.pi)
    disc = b * b - 4.0 * k
    sigma = b / 2.0 if disc <= 0 else (b - math.sqrt(disc)) / 2.0
    return 4.0 / sigma if sigma > 0 else math.inf


def _judge(res: FitResult, data: list[StepData], x: np.ndarray, par: _Params, kp: float,
           counts_per_rev: int) -> None:
    """Raise IdentifyError if the model is wrong or a parameter is not determined (in this
    order); record a warning in ``res.warnings`` for every interval that is merely wide."""
    src = ", ".join(dict.fromkeys(d.log.source for d in data))
    per_rad = counts_per_rev / (2.0 * math.pi)
    settle = settling_time(res.plant.A, res.plant.B, kp, counts_per_rev)
    steps = (f"record more steps in both directions of about {0.5 / kp:.0f} counts "
             f"({0.5 / kp / per_rad:.2f} rad at --kp {kp:g}), each held at least "
             f"{max(settle, 0.3):.2g} s so the wheel settles")
    if res.steps < MIN_STEPS:
        raise IdentifyError(src, f"only {res.steps} step response: at least {MIN_STEPS} (one up, "
                            "one down) are needed to estimate the confidence intervals", steps)
    f_dead = max(res.plant.fs_pos, res.plant.fs_neg)
    if f_dead >= DEADZONE_MIN_FRICTION and f_dead / kp < MIN_DEADZONE_COUNTS:
        raise IdentifyError(src, f"--kp {kp:g} PWM/count is too coarse for this wheel: its "
                            f"friction dead zone F/kp = {f_dead / kp:.2g} counts is narrower than "
                            f"{MIN_DEADZONE_COUNTS:g} counts, so single encoder counts decide "
                            "where the wheel sticks and the fit is not reliable",
                            f"record the steps with --kp <= {f_dead / MIN_DEADZONE_COUNTS:.3g} "
                            "(F/3) and steps of about 0.5/kp counts")
    if not math.isfinite(res.nrmse) or res.nrmse > MAX_NRMSE:
        raise IdentifyError(src, f"the reduced model does not reproduce the log (NRMSE "
                            f"{res.nrmse:.1%} > {MAX_NRMSE:.0%}, RMS residual "
                            f"{res.rms_counts:.1f} counts)", "check that --kp and "
                            "--counts-per-rev are the firmware's, that the wheel ran free "
                            "(no load, no slipping), and record the step experiment again")
    for i, name in enumerate(par.names[:2]):
        if x[i] <= par.lo[i] + 1e-9 or x[i] >= par.hi[i] - 1e-9:
            value = math.exp(x[i])
            raise IdentifyError(src, f"the fit ran into the bound of {name} ({value:.4g}): "
                                f"{name} is not determined", steps)
    best = min(c for c, _ in res.optima)
    for cost, other in res.optima:
        if cost > best * (1.0 + UNIQUE_COST_RATIO):
            continue
        for i, name in enumerate(("A", "B")):
            val = getattr(res.plant, name)
            alt = math.exp(other[i])
            if abs(alt - val) > max(2.0 * res.ci[name], UNIQUE_MIN_REL * val):
                raise IdentifyError(src, f"the fit is not unique: another start ended at {name} "
                                    f"= {alt:.4g} instead of {val:.4g} (their 95 % intervals of "
                                    f"+- {res.ci[name]:.2g} do not overlap) with a sum of "
                                    f"squares only {cost / best - 1:.0%} higher", steps +
                                    "; or use a smaller --kp")
    for name in ("A", "B"):
        val = getattr(res.plant, name)
        rel = res.ci[name] / val if val > 0 else math.inf
        if math.isfinite(rel) and rel <= WARN_REL_CI:
            continue
        fix = steps
        if abs(res.corr_ab) > RATIO_ONLY_CORR:
            f_max = max(res.plant.fs_pos, res.plant.fs_neg)
            top = f" (at most F/3 = {f_max / MIN_DEADZONE_COUNTS:.3g})" if f_max > 0 else ""
            fix = (f"only the top speed A/B = {res.plant.A / res.plant.B:.3g} rad/s per PWM is "
                   "known well: the loop is too slow to show the time constant 1/B = "
                   f"{1 / res.plant.B:.2g} s; "
                   f"record with a larger --kp{top} or with larger steps that saturate u for "
                   "a moment")
        what = (f"{name} = {val:.4g} +- {rel:.0%} (95 %, {res.steps} step responses; "
                f"correlation of A and B {res.corr_ab:.3f})")
        if not math.isfinite(rel) or rel >= REFUSE_REL_CI:
            raise IdentifyError(src, f"the log does not determine {name}: {what}; a parameter "
                                f"whose 95 % interval is +- {REFUSE_REL_CI:.0%} or wider is "
                                "not determined", fix)
        res.warnings.append(f"{src}: {what} is wider than +- {WARN_REL_CI:.0%}; {fix}")
    if par.mode == "fitted":
        for name in par.names[2:]:
            half = res.ci[name]
            if math.isfinite(half) and half <= WARN_FRICTION_CI:
                continue
            way = "forward" if name.endswith("pos") else "backward"
            what = f"static friction {way} +- {half:.3g} PWM (95 %)"
            fix = "measure it with an open-loop ramp log (--friction-log) or pass --static-friction"
            if not math.isfinite(half) or half >= REFUSE_FRICTION_CI:
                raise IdentifyError(src, f"the log does not determine the {what}; a friction "
                                    f"whose 95 % interval is +- {REFUSE_FRICTION_CI:g} PWM or "
                                    "wider is not determined", fix)
            res.warnings.append(f"{src}: the {what} is wider than +- {WARN_FRICTION_CI:g} PWM; "
                                f"{fix}")
