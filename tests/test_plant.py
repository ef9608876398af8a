"""Tests of the nonlinear climbing-robot plant (sim/plant.py) and its parameters (sim/params.py)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from climbgen.sim import params as P
from climbgen.sim.plant import GRAY, BridgeInput, Disturbances, Plant

TS = 1e-3
BRAKE = BridgeInput(0.0, True, True)
COAST = BridgeInput(0.0, False, False, enable=False)
#: A robot on a level floor (no gravity load), the paper's motor identification set-up.
LEVEL = P.RobotParams(inclination=0.0)
FRICTION_ONLY = Disturbances(friction=True, gravity=False, adhesion=False)


def drive_all(plant: Plant, bi: BridgeInput) -> dict[str, BridgeInput]:
    return {a: bi for a in plant.axes}


def zoh_reference(A: float, B: float, u: np.ndarray) -> np.ndarray:
    """theta[k] after k periods of A/(s(s+B)) driven by u held over each period (exact ZOH)."""
    ad, bd, _, _, _ = cont2discrete((np.array([[0.0, 1.0], [0.0, -B]]), np.array([[0.0], [A]]),
                                     np.eye(2), np.zeros((2, 1))), TS, method="zoh")
    x = np.zeros(2)
    out = []
    for uk in u:
        x = ad @ x + bd[:, 0] * uk
        out.append(x[0])
    return np.array(out)


# ---------------------------------------------------------------------------- parameters
def test_defaults_reproduce_table1_from_physical_parameters():
    axes, robot = P.paper_robot()
    for name, target in (("left", (159.0, 11.0)), ("right", (260.0, 13.0))):
        p = axes[name]
        n, eta = p.gear_ratio, p.gear_efficiency
        # Recompute from the raw physical fields, independently of AxisParams.reduced_model.
        jw = eta * n**2 * p.rotor_inertia + p.load_inertia + robot.mass * robot.wheel_radius**2 / 2
        A = eta * n * p.kt * (p.supply_voltage - p.bridge_drop) / p.resistance / jw
        B = eta * n**2 * (p.kt * p.ke / p.resistance + p.viscous_friction) / jw
        assert A == pytest.approx(target[0], rel=1e-9)
        assert B == pytest.approx(target[1], rel=1e-9)
        assert p.reduced_model(robot) == pytest.approx(target, rel=1e-12)
        # The data-sheet-class values are what the docs say, and derived values are physical.
        assert (p.kt, p.ke, p.resistance, p.gear_ratio) == (0.0223, 0.0223, 8.0, 18.75)
        assert p.counts_per_rev == 1200
        assert p.effective_voltage == 22.0
        assert p.load_inertia > 0 and p.viscous_friction > 0
        # Friction: 0.06 duty breaks away, Coulomb 0.0238/0.474 duty, vs 0.0105 rad/s at the wheel.
        assert p.static_friction == pytest.approx(0.06 * p.duty_torque_motor, rel=1e-12)
        assert p.coulomb_friction / p.duty_torque_motor == pytest.approx(0.0238 / 0.474, rel=1e-12)
        assert p.stribeck_velocity / n == pytest.approx(0.0105, rel=1e-12)
        assert p.coulomb_friction < p.static_friction


def test_for_reduced_model_other_motor_and_limits():
    robot = P.RobotParams(mass=0.8, wheel_radius=0.025)
    p = P.for_reduced_model(400.0, 20.0, robot, kt=0.03, ke=0.03, resistance=6.0, gear_ratio=30.0)
    assert p.reduced_model(robot) == pytest.approx((400.0, 20.0), rel=1e-12)
    assert p.counts_per_rev == 64 * 30
    with pytest.raises(ValueError, match="too large"):
        P.for_reduced_model(5000.0, 10.0)
    with pytest.raises(ValueError, match="back-EMF"):
        P.for_reduced_model(159.0, 0.5)
    with pytest.raises(TypeError):
        P.for_reduced_model(159.0, 11.0, viscous_friction=1e-4)
    with pytest.raises(ValueError):
        P.AxisParams(resistance=-1.0)
    rows = P.parameter_table()
    assert {r["name"] for r in rows} >= {"AxisParams.kt", "RobotParams.mass"}
    assert all(r["unit"] and r["source"] for r in rows)


def test_bridge_input_validation():
    with pytest.raises(ValueError):
        BridgeInput(1.5, True, False)
    with pytest.raises(ValueError):
        BridgeInput(float("nan"), True, False)
    assert BridgeInput.signed(-0.3) == BridgeInput(0.3, False, True)


# ---------------------------------------------------------------------------- linear plant
@pytest.mark.parametrize("case", ["left", "right", "other"])
def test_undisturbed_plant_equals_zoh_reduced_model(case):
    if case == "other":
        robot = P.RobotParams(mass=0.8, wheel_radius=0.025)
        axes = {"x": P.for_reduced_model(90.0, 4.0, robot, kt=0.03, ke=0.03, resistance=6.0)}
        A, B = 90.0, 4.0
    else:
        axes, robot = P.paper_robot()
        axes = {case: axes[case]}
        A, B = P.PAPER_TABLE1[case]["A"], P.PAPER_TABLE1[case]["B"]
    name = next(iter(axes))
    rng = np.random.default_rng(7)
    u = rng.uniform(-1.0, 1.0, 2000)
    u[rng.random(2000) < 0.3] = 0.0
    plant = Plant(axes, robot, disturbances=False)
    theta = []
    for uk in u:
        bi = BRAKE if (uk == 0.0 and len(theta) % 2) else BridgeInput.signed(float(uk))
        plant.step({name: bi})
        theta.append(plant.angle(name))
    ref = zoh_reference(A, B, u)
    assert np.max(np.abs(np.array(theta) - ref)) < 1e-6
    assert plant.time == pytest.approx(2.0)


# ---------------------------------------------------------------------------- integration
def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _reference(t: float) -> float:
    """Move up 1 rad, hold, move down, hold: stops where static friction catches the wheel."""
    return _smoothstep((t - 0.1) / 0.4) - 0.7 * _smoothstep((t - 1.0) / 0.3) \
        + 0.2 * _smoothstep((t - 1.6) / 0.1)


def closed_loop(substeps: int, T: float = 2.5) -> tuple[dict[str, np.ndarray], int]:
    """Float PID on the true angle, all disturbances on (vertical wall), paper robot."""
    plant = Plant(*P.paper_robot(), substeps=substeps, disturbances=True)
    kp, ki, kd = 6.0, 20.0, 0.15
    integ = {a: 0.0 for a in plant.axes}
    out = {a: [] for a in plant.axes}
    stick_events, was = 0, {a: False for a in plant.axes}
    for k in range(int(round(T / TS))):
        t = k * TS
        cmd = {}
        for a in plant.axes:
            e = _reference(t) - plant.angle(a)
            integ[a] += e * TS
            u = kp * e + ki * integ[a] - kd * plant.speed(a)
            cmd[a] = BridgeInput.signed(max(-1.0, min(1.0, u)))
        plant.step(cmd)
        for a in plant.axes:
            out[a].append(plant.angle(a))
            stuck = plant.is_stuck(a)
            stick_events += stuck and not was[a]
            was[a] = stuck
    return {a: np.array(v) for a, v in out.items()}, stick_events


def test_halving_the_integration_step_changes_closed_loop_by_less_than_1e5():
    r20, n20 = closed_loop(20)
    r40, n40 = closed_loop(40)
    assert n20 >= 4 and n20 == n40          # the run does go through stick/slip transitions
    for a in r20:
        assert np.max(np.abs(r20[a] - r40[a])) < 1e-5
        assert abs(r20[a][-1] - _reference(2.5)) < 0.05   # and the loop does track


def _event_reference(p: P.AxisParams, robot: P.RobotParams, u: np.ndarray) -> np.ndarray:
    """Independent reference: DOP853 + zero-crossing events + Karnopp stick rule, per period."""
    jw = p.wheel_inertia(robot)
    n, eta = p.gear_ratio, p.gear_efficiency
    gs, gc = eta * n * p.static_friction, eta * n * p.coulomb_friction
    rr, tg = robot.rolling_torque, robot.gravity_torque
    vs = p.stribeck_velocity / n
    ku, d = p.duty_torque, p.damping_driven
    th, w, stuck = 0.0, 0.0, False
    out = []
    for uk in u:
        drive = ku * uk - tg
        t, end = 0.0, TS
        while t < end:
            if w == 0.0:
                if abs(drive) <= gs + rr:
                    stuck = True
                    break
                s = math.copysign(1.0, drive)
            else:
                s = math.copysign(1.0, w)
            stuck = False

            def rhs(_t, x, s=s):
                fr = s * (gc + (gs - gc) * math.exp(-max(s * x[1], 0.0) / vs) + rr)
                return [x[1], (drive - d * x[1] - fr) / jw]

            def zero(_t, x):
                return x[1]
            zero.terminal, zero.direction = True, -s
            sol = solve_ivp(rhs, (t, end), [th, w], method="DOP853", rtol=1e-12, atol=1e-14,
                            events=zero)
            th, w = sol.y[0, -1], sol.y[1, -1]
            if sol.status == 1:
                t = sol.t_events[0][0]
                th, w = sol.y_events[0][0][0], 0.0
            else:
                t = end
        out.append(th)
    return np.array(out)


@pytest.mark.parametrize("wall", ["level", "vertical"])
def test_stick_slip_matches_independent_event_driven_reference(wall):
    robot = LEVEL if wall == "level" else P.RobotParams()
    axes, robot = P.paper_robot(robot)
    p = axes["left"]
    k = np.arange(1200)
    bias = 0.0 if wall == "level" else robot.gravity_torque / p.duty_torque
    u = bias + 0.12 * np.sin(2 * np.pi * k * TS / 0.6)   # reversals and stick phases
    plant = Plant({"left": p}, robot)
    got = []
    stuck_steps = 0
    for uk in u:
        plant.step({"left": BridgeInput.signed(float(uk))})
        got.append(plant.angle("left"))
        stuck_steps += plant.is_stuck("left")
    ref = _event_reference(p, robot, u)
    assert stuck_steps > 50
    assert np.max(np.abs(np.array(got) - ref)) < 1e-7


# ---------------------------------------------------------------------------- friction
def test_below_static_friction_nothing_moves_and_above_it_moves():
    axes, robot = P.paper_robot(LEVEL)
    plant = Plant(axes, robot, disturbances=FRICTION_ONLY)
    for k in range(5000):
        u = 0.05 if (k // 700) % 2 == 0 else -0.05
        plant.step(drive_all(plant, BridgeInput.signed(u)))
        for a in plant.axes:
            assert plant.angle(a) == 0.0 and plant.speed(a) == 0.0 and plant.counts(a) == 0
    plant = Plant(axes, robot, disturbances=FRICTION_ONLY)
    for _ in range(500):
        plant.step(drive_all(plant, BridgeInput.signed(0.07)))
    for a in plant.axes:
        assert plant.speed(a) > 0.1 and plant.counts(a) > 10
        assert not plant.is_stuck(a)


def test_stiction_also_holds_after_motion_without_creep():
    axes, robot = P.paper_robot(LEVEL)
    plant = Plant(axes, robot)   # friction and adhesion on, level floor
    for _ in range(300):
        plant.step(drive_all(plant, BridgeInput.signed(0.5)))
    for _ in range(5000):
        plant.step(drive_all(plant, BridgeInput.signed(0.055)))   # below break-away again
    held = {a: plant.angle(a) for a in plant.axes}
    assert all(plant.is_stuck(a) for a in plant.axes)
    for _ in range(5000):
        plant.step(drive_all(plant, BridgeInput.signed(-0.065)))  # rolling resistance holds it
    for a in plant.axes:
        assert plant.angle(a) == held[a] and plant.speed(a) == 0.0


@pytest.mark.parametrize("ratio", [0.8, 1.25])
@pytest.mark.parametrize("bridge", ["zero_duty", "brake", "coast"])
def test_gravity_hold_or_slide_is_consistent_with_static_friction(ratio, bridge):
    """Zero command on a vertical wall: holds iff gravity torque <= static + rolling friction."""
    probe = P.paper_robot().axes["left"]
    hold = probe.gear_efficiency * probe.gear_ratio * probe.static_friction \
        + P.RobotParams().rolling_torque
    robot = P.RobotParams()
    mass = ratio * hold * robot.n_wheels / (robot.gravity * robot.wheel_radius)
    axes, robot = P.paper_robot(P.RobotParams(mass=mass))
    assert (robot.gravity_torque <= hold) == (ratio < 1)
    plant = Plant(axes, robot)
    bi = {"zero_duty": BridgeInput.signed(0.0), "brake": BRAKE, "coast": COAST}[bridge]
    for _ in range(2000):
        plant.step(drive_all(plant, bi))
    for a, p in axes.items():
        if ratio < 1:
            assert plant.angle(a) == 0.0 and plant.is_stuck(a)
        else:
            assert plant.angle(a) < -0.01 and plant.counts(a) < 0
            # Steady slide: gravity = Coulomb + rolling + damping * speed.
            jw_n = p.gear_efficiency * p.gear_ratio
            damping = p.damping_coast if bridge == "coast" else p.damping_driven
            v = -(robot.gravity_torque - jw_n * p.coulomb_friction - robot.rolling_torque) / damping
            tau = p.wheel_inertia(robot) / damping
            if 2.0 > 8 * tau:
                assert plant.speed(a) == pytest.approx(v, rel=1e-6)
            else:
                assert v < plant.speed(a) < 0


def test_brake_stops_faster_than_coast():
    axes, robot = P.paper_robot(LEVEL)
    stop_steps = {}
    for name, bi in (("brake", BRAKE), ("coast", COAST)):
        plant = Plant(axes, robot)
        for a in plant.axes:
            plant.set_state(a, 0.0, 15.0)
        k = 0
        while not all(plant.is_stuck(a) for a in plant.axes):
            plant.step(drive_all(plant, bi))
            k += 1
            assert k < 20000
        stop_steps[name] = k
        assert all(plant.speed(a) == 0.0 for a in plant.axes)
    assert stop_steps["brake"] < stop_steps["coast"]
    # Without any disturbance, coast with the derived viscous b still decays, but slower.
    plant_b = Plant(axes, robot, disturbances=False)
    plant_c = Plant(axes, robot, disturbances=False)
    for pl in (plant_b, plant_c):
        pl.set_state("left", 0.0, 15.0)
    for _ in range(100):
        plant_b.step(drive_all(plant_b, BRAKE))
        plant_c.step(drive_all(plant_c, COAST))
    assert 0 < plant_b.speed("left") < plant_c.speed("left")


def test_friction_spread_is_seeded():
    axes, robot = P.paper_robot(LEVEL)
    run = []
    for seed in (1, 1, 2):
        plant = Plant(axes, robot, seed=seed, friction_spread=0.3)
        for _ in range(300):
            plant.step(drive_all(plant, BridgeInput.signed(0.3)))
        run.append(plant.angle("left"))
    assert run[0] == run[1] != run[2]


# ---------------------------------------------------------------------------- encoder
def _decode(prev: tuple[int, int], edges: list[tuple[int, int]]) -> int:
    """Net count of a list of quadrature states, starting after state ``prev``; asserts Gray."""
    net = 0
    for e in edges:
        d = (GRAY.index(e) - GRAY.index(prev)) % 4
        assert d in (1, 3), f"invalid quadrature transition {prev} -> {e}"
        net += 1 if d == 1 else -1
        prev = e
    return net


def test_encoder_edges_are_gray_and_add_up():
    axes, robot = P.paper_robot()
    plant = Plant(axes, robot, initial_counts={"left": -5, "right": 123456})
    assert plant.counts("left") == -5 and plant.counts("right") == 123456
    rng = np.random.default_rng(3)
    for k in range(3000):
        if k % 40 == 0:
            u = float(rng.uniform(-1, 1))
        before = {a: plant.counts(a) for a in plant.axes}
        plant.step(drive_all(plant, BridgeInput.signed(u)))
        for a in plant.axes:
            e = plant.edges(a)
            delta = plant.counts(a) - before[a]
            assert _decode(GRAY[before[a] % 4], e) == delta
            assert len(e) >= abs(delta)
            if e:
                assert e[-1] == GRAY[plant.counts(a) % 4]
    # counts = floor(angle * 1200 / 2 pi) + offset
    for a, off in (("left", -5), ("right", 123456)):
        assert plant.counts(a) == off + math.floor(plant.angle(a) * 1200 / (2 * math.pi))


@pytest.mark.parametrize("dist", [False, True])
def test_edges_follow_a_reversal_within_one_period(dist):
    """Just below count 11, moving up slowly, full reverse: crosses 11 and comes back in 1 ms."""
    axes, robot = P.paper_robot()
    plant = Plant({"left": axes["left"]}, robot, disturbances=dist)
    c = 2 * math.pi / 1200
    plant.set_state("left", (11 - 0.004) * c, 0.1)
    assert plant.counts("left") == 10
    plant.step({"left": BridgeInput.signed(-1.0)})
    assert plant.counts("left") == 10 and plant.speed("left") < 0
    assert plant.edges("left") == [GRAY[11 % 4], GRAY[10 % 4]]


def test_counter16_wraps():
    axes, robot = P.paper_robot(LEVEL)
    plant = Plant(axes, robot, disturbances=False, initial_counts={"left": 65530, "right": 3})
    seen_l, seen_r = [], []
    for _ in range(200):
        plant.step({"left": BridgeInput.signed(0.5), "right": BridgeInput.signed(-0.5)})
        seen_l.append(plant.counter16("left"))
        seen_r.append(plant.counter16("right"))
        assert plant.counter16("left") == plant.counts("left") % 65536
        assert plant.counter16("right") == plant.counts("right") % 65536
        assert 0 <= plant.counter16("right") < 65536
    assert plant.counts("left") > 65536 and min(seen_l) < 100
    assert plant.counts("right") < 0 and max(seen_r) > 65000


def test_set_state_and_api_errors():
    axes, robot = P.paper_robot()
    plant = Plant(axes, robot)
    plant.set_state("left", 1.0, -2.0)
    assert plant.angle("left") == 1.0 and plant.speed("left") == -2.0
    assert plant.counts("left") == math.floor(1200 / (2 * math.pi))
    assert plant.edges("left") == []
    with pytest.raises(KeyError):
        plant.step({"left": BRAKE})
    with pytest.raises(KeyError):
        Plant(axes, robot, initial_counts={"middle": 1})
    with pytest.raises(ValueError, match="substeps"):
        Plant({"x": P.for_reduced_model(100.0, 5000.0)}, robot, ts=1e-3, substeps=1)


def test_speed_10s_two_axes_under_1_5s():
    plant = Plant(*P.paper_robot())
    integ = {a: 0.0 for a in plant.axes}
    t0 = time.perf_counter()
    for k in range(10000):
        t = k * TS
        cmd = {}
        for a in plant.axes:
            e = 0.5 * math.sin(2 * math.pi * 0.5 * t) - plant.angle(a)
            integ[a] += e * TS
            u = 6.0 * e + 20.0 * integ[a] - 0.15 * plant.speed(a)
            cmd[a] = BridgeInput.signed(max(-1.0, min(1.0, u)))
        plant.step(cmd)
        plant.counter16("left"), plant.edges("left")
    assert time.perf_counter() - t0 < 1.5
