"""Random-wheel sweep of ``climbgen identify`` (not a test: about 1 s per wheel).

    PYTHONPATH=. python tests/identify_sweep.py [N] [SEED]

Draws N wheels with A in 50..600, B in 3..40 (log-uniform), static friction 0.02..0.12 per
direction (up to 15 % asymmetric), half of them with a Stribeck drop to 60..90 % of it, all
with torque noise, encoder glitches and a 0.2 ms electrical lag; designs the experiment as
docs/identify.md recommends (kp 0.005, larger for an overdamped loop, at most F/3.5; steps of
about 1/kp counts); fits with a ramp log (every Stribeck wheel, half of the others) or with
the friction fitted; prints one row per wheel and the largest errors.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import identify_plant as ip  # noqa: E402

from climbgen.codegen.identify import IdentifyError, fit, friction, logs  # noqa: E402

CPR = 1200
S8 = [1.0, -2.0, 1.5, -0.5, -1.0, 1.0, -0.8, 0.4]


def main(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    errors = []
    for trial in range(n):
        a = float(np.exp(rng.uniform(np.log(50), np.log(600))))
        b = float(np.exp(rng.uniform(np.log(3), np.log(40))))
        fs = float(rng.uniform(0.02, 0.12))
        fs2 = fs * float(rng.uniform(0.85, 1.15))
        stribeck = bool(rng.uniform() < 0.5)
        drop = float(rng.uniform(0.6, 0.9))
        w = ip.Wheel(a, b, fs, fs2, fs * drop if stribeck else None,
                     fs2 * drop if stribeck else None, vs=0.02, torque_noise=0.003,
                     glitch_prob=0.001, tau_e=0.0002)
        kp = 0.005
        wn = math.sqrt(a * kp * CPR / (2 * math.pi))
        zeta = b / (2 * wn)
        if zeta > 1.0:
            kp = min(0.02, kp * zeta ** 2)
        kp = min(kp, min(fs, fs2) / 3.5)
        scale = min(1.0, 1.0 / kp / (CPR / (2 * math.pi)))
        hold = max(1.0, min(2.5, 4.0 / min(b, 2 * wn)))
        use_ramp = stribeck or bool(rng.uniform() < 0.5)
        head = (f"{trial:3d} A {a:6.1f} B {b:5.2f} F {fs:.3f}/{fs2:.3f} "
                f"{'stribeck' if stribeck else 'coulomb '} kp {kp:.4f} "
                f"{'ramp' if use_ramp else 'fit '}")
        try:
            rows = ip.step_log(w, [s * scale for s in S8], hold, kp=kp, seed=trial)
            log = logs.parse(ip.to_csv(rows), "steps")
            pos_c = logs.counts(log, CPR)
            logs.check_step(log, pos_c, kp, CPR)
            data = fit.StepData(log, log.ref * CPR / (2 * math.pi), pos_c)
            known = None
            if use_ramp:
                rlog = logs.parse(ip.to_csv(ip.ramp_log(w, 0.02, max(fs, fs2) + 0.04,
                                                        seed=trial)), "ramp")
                r = friction.static_friction(rlog, logs.counts(rlog, CPR), CPR)
                known = (r.f_pos, r.f_neg)
            res = fit.fit([data], kp, CPR, known, "ramp")
        except IdentifyError as exc:
            print(f"{head}: REFUSED {exc}")
            continue
        est = res.plant
        e = (est.A / a - 1, est.B / b - 1, max(abs(est.fs_pos - fs), abs(est.fs_neg - fs2)))
        errors.append(e)
        print(f"{head}: A {e[0]:+.2%} (+- {res.ci['A'] / res.plant.A:.2%})  B {e[1]:+.2%} "
              f"(+- {res.ci['B'] / res.plant.B:.2%})  static friction {e[2]:.4f} PWM")
    if errors:
        worst = np.abs(np.array(errors)).max(axis=0)
        print(f"accepted {len(errors)} of {n}; largest |error|: A {worst[0]:.2%}, "
              f"B {worst[1]:.2%}, static friction {worst[2]:.4f} PWM")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 40,
         int(sys.argv[2]) if len(sys.argv) > 2 else 123)
