"""Physical parameters of the climbing-robot plant (SI units), and their derivation.

Every field carries ``metadata`` with its unit, its frame (motor shaft or wheel) and its source;
:func:`parameter_table` turns that into rows for docs/plant.md.

The paper (Table 1) only gives the *reduced* model of each wheel axis,
``theta(s)/u(s) = A / (s (s + B))`` with ``u`` the signed PWM duty in [-1, 1], identified with the
robot on the wall.  We build a physical model around it:

* the motor (Kt, Ke, R, rotor inertia), gearbox (ratio, efficiency) and L298N bridge
  (supply, saturation drop) take Pololu 37D 24 V / ST L298 data-sheet-class values;
* the robot (mass, wheel radius, magnet force, rolling resistance) takes plausible values for a
  small two-wheel magnetic climber;
* the two remaining free parameters of each axis, the motor-shaft viscous friction ``b`` and the
  lumped extra wheel-side inertia ``load_inertia``, are *derived* so that the undisturbed axis
  reproduces (A, B) exactly (:func:`for_reduced_model`).

Model at the wheel (see docs/plant.md), gearbox = ratio N with constant efficiency eta applied to
the net torque the motor shaft delivers::

    J_w  = eta N^2 J_m + load_inertia + m r^2 / n_wheels
    K_u  = eta N Kt (Vs - Vdrop) / R        (N m at the wheel per unit duty, at stall)
    D    = eta N^2 (Kt Ke / R + b)          (N m s/rad at the wheel, bridge driving or braking)
    A    = K_u / J_w,   B = D / J_w
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, NamedTuple

#: Standard gravity, m/s^2.
G0 = 9.80665


def _p(unit: str, frame: str, source: str) -> dict[str, str]:
    return {"unit": unit, "frame": frame, "source": source}


# --- Data-sheet-class values -------------------------------------------------------------------
#: Pololu 37D 24 V 18.75:1 gearmotor (items #4681/#4691), data sheet class values, at 24 V:
#: no-load 530 rpm at the output and 0.1 A; extrapolated stall 95 kg*mm (0.932 N m) at the output;
#: stall current about 3 A (the data sheet says the 24 V versions draw about half the current of
#: the 12 V ones, which stall at 5.5 A); max efficiency point 450 rpm, 13 kg*mm, 0.49 A.
POLOLU_37D_24V = {
    "supply_v": 24.0,
    "no_load_rpm_out": 530.0,
    "no_load_current_a": 0.1,
    "stall_current_a": 3.0,
    "stall_torque_out_nm": 0.095 * G0,  # 95 kg*mm
    "gear_ratio": 18.75,
    "encoder_cpr_motor": 64,
}
_R = POLOLU_37D_24V["supply_v"] / POLOLU_37D_24V["stall_current_a"]  # 8.0 ohm
_W0_MOTOR = POLOLU_37D_24V["no_load_rpm_out"] * POLOLU_37D_24V["gear_ratio"] * 2 * math.pi / 60
_KE = (POLOLU_37D_24V["supply_v"] - POLOLU_37D_24V["no_load_current_a"] * _R) / _W0_MOTOR
#: Kt = Ke rounded to 3 significant digits (0.0223 N m/A; the raw value is 0.022295).
DEFAULT_KT = 0.0223
DEFAULT_R = _R
#: Gear efficiency from the stall point: stall torque / (N Kt (I_stall - I_0)) = 0.77.
DEFAULT_GEAR_EFFICIENCY = 0.77
#: Rotor inertia: Pololu does not publish it.  2e-6 kg m^2 is the class value of a 35 mm,
#: ~10 W brushed can motor (e.g. a 30-40 mm Pittman/Ametek motor lists 3.2e-6) and gives a
#: mechanical time constant R J_m / (Kt Ke) = 32 ms.  Estimate, not a data-sheet number.
DEFAULT_ROTOR_INERTIA = 2.0e-6
#: ST L298 data sheet: V_CEsat(H) + V_CEsat(L) (source + sink saturation) is about 1.8-3.2 V
#: at 1 A and up to 4.9 V at 2 A; we take 2 V total as the brief states.
DEFAULT_BRIDGE_DROP = 2.0

# --- Paper values (Table 1, and the frame they are consistent in) ------------------------------
#: Table 1 of the paper, verbatim.  J and K are at the gearmotor output ("motor axis"), K in
#: N m per unit duty: K/J = 263 is close to A_2 = 260.  In that frame the friction numbers are
#: consistent (Coulomb 0.0238 N m = 0.050 duty < static 0.06 duty); read at the bare motor
#: shaft, 0.0238 N m would be 0.39 duty of this motor's stall torque, far above the 0.06 duty the
#: paper measures for break-away (see docs/plant.md, "Friction frame").
PAPER_TABLE1 = {
    "left": {"A": 159.0, "B": 11.0},
    "right": {"A": 260.0, "B": 13.0},
    "static_duty": 0.06,
    "J": 0.0018,
    "K": 0.474,
    "coulomb_torque": 0.0238,
    "stribeck_velocity": 0.0105,
}
#: Coulomb friction in duty units: 0.0238 N m / 0.474 N m per duty.
PAPER_COULOMB_DUTY = PAPER_TABLE1["coulomb_torque"] / PAPER_TABLE1["K"]
#: Stribeck velocity at the gearmotor output (wheel), rad/s.
PAPER_STRIBECK_WHEEL = PAPER_TABLE1["stribeck_velocity"]


@dataclass(frozen=True)
class AxisParams:
    """One wheel axis: DC motor, gearbox, encoder, L298N bridge channel and motor friction."""

    kt: float = field(default=DEFAULT_KT, metadata=_p(
        "N m/A", "motor", "Pololu 37D 24V data sheet class values: Ke = (24 V - 0.1 A * 8 ohm) / "
        "(530 rpm * 18.75) = 0.0223 V s/rad; Kt = Ke (SI)"))
    ke: float = field(default=DEFAULT_KT, metadata=_p(
        "V s/rad", "motor", "= kt (paper's assumption K_b = K)"))
    resistance: float = field(default=DEFAULT_R, metadata=_p(
        "ohm", "motor", "Pololu 37D 24V data sheet class values: 24 V / 3 A stall = 8 ohm"))
    rotor_inertia: float = field(default=DEFAULT_ROTOR_INERTIA, metadata=_p(
        "kg m^2", "motor", "estimate for a 35 mm brushed motor (not published by Pololu)"))
    viscous_friction: float = field(default=0.0, metadata=_p(
        "N m s/rad", "motor", "DERIVED from B (for_reduced_model); effective, lumps all "
        "speed-proportional losses the identified B contains"))
    gear_ratio: float = field(default=18.75, metadata=_p(
        "-", "-", "Pololu 37D 18.75:1 (paper section 2.2)"))
    gear_efficiency: float = field(default=DEFAULT_GEAR_EFFICIENCY, metadata=_p(
        "-", "-", "Pololu 37D 24V data sheet class values: 0.932 N m / (18.75 * 0.0223 * 2.9 A)"))
    load_inertia: float = field(default=0.0, metadata=_p(
        "kg m^2", "wheel", "DERIVED from A (for_reduced_model): wheel, tyre, magnets and "
        "whatever else the identified A lumps in"))
    encoder_cpr_motor: float = field(default=64, metadata=_p(
        "counts/rev", "motor", "Pololu 64 CPR encoder, 4x decoding (paper section 2.2)"))
    supply_voltage: float = field(default=24.0, metadata=_p(
        "V", "-", "paper section 2.2: 24 V supply"))
    bridge_drop: float = field(default=DEFAULT_BRIDGE_DROP, metadata=_p(
        "V", "-", "ST L298 data sheet V_CEsat source + sink, about 2 V total"))
    static_friction: float = field(default=0.0, metadata=_p(
        "N m", "motor", "paper Table 1: 0.06 duty, converted at stall: 0.06 Kt (Vs - Vdrop)/R"))
    coulomb_friction: float = field(default=0.0, metadata=_p(
        "N m", "motor", "paper Table 1: 0.0238 N m at K = 0.474 N m/duty = 0.0502 duty, converted "
        "like static_friction"))
    stribeck_velocity: float = field(default=PAPER_STRIBECK_WHEEL * 18.75, metadata=_p(
        "rad/s", "motor", "paper Table 1: 0.0105 rad/s at the gearmotor output, times N"))

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"AxisParams.{f.name} = {v!r}: must be a finite number")
        for name in ("kt", "ke", "resistance", "gear_ratio", "gear_efficiency", "encoder_cpr_motor",
                     "supply_voltage"):
            if getattr(self, name) <= 0:
                raise ValueError(f"AxisParams.{name} = {getattr(self, name)!r}: must be > 0")
        for name in ("rotor_inertia", "viscous_friction", "load_inertia", "bridge_drop",
                     "static_friction", "coulomb_friction"):
            if getattr(self, name) < 0:
                raise ValueError(f"AxisParams.{name} = {getattr(self, name)!r}: must be >= 0")
        if self.gear_efficiency > 1:
            raise ValueError(f"AxisParams.gear_efficiency = {self.gear_efficiency!r}: must be <= 1")
        if self.bridge_drop >= self.supply_voltage:
            raise ValueError("AxisParams.bridge_drop must be below supply_voltage")
        if self.stribeck_velocity <= 0:
            raise ValueError(f"AxisParams.stribeck_velocity = {self.stribeck_velocity!r}: must be > 0")

    # Derived quantities (all at the wheel unless named otherwise).
    @property
    def effective_voltage(self) -> float:
        """Vs - Vdrop: terminal voltage at duty 1, V."""
        return self.supply_voltage - self.bridge_drop

    @property
    def counts_per_rev(self) -> float:
        """Encoder counts per wheel revolution (64 * 18.75 = 1200)."""
        return self.encoder_cpr_motor * self.gear_ratio

    @property
    def duty_torque_motor(self) -> float:
        """Motor-shaft torque one unit of duty produces at stall, N m."""
        return self.kt * self.effective_voltage / self.resistance

    @property
    def duty_torque(self) -> float:
        """K_u: wheel torque per unit duty at stall, N m."""
        return self.gear_efficiency * self.gear_ratio * self.duty_torque_motor

    @property
    def damping_driven(self) -> float:
        """D: wheel-side viscous coefficient with the bridge driving or braking, N m s/rad."""
        n = self.gear_ratio
        return self.gear_efficiency * n * n * (self.kt * self.ke / self.resistance
                                               + self.viscous_friction)

    @property
    def damping_coast(self) -> float:
        """Wheel-side viscous coefficient with the bridge open (coast): no back-EMF current."""
        n = self.gear_ratio
        return self.gear_efficiency * n * n * self.viscous_friction

    def wheel_inertia(self, robot: "RobotParams") -> float:
        """J_w: total inertia seen at the wheel, kg m^2."""
        n = self.gear_ratio
        return (self.gear_efficiency * n * n * self.rotor_inertia + self.load_inertia
                + robot.reflected_inertia)

    def reduced_model(self, robot: "RobotParams") -> tuple[float, float]:
        """(A, B) of the undisturbed axis: A in rad/s^2 per unit duty, B in 1/s."""
        jw = self.wheel_inertia(robot)
        return self.duty_torque / jw, self.damping_driven / jw


@dataclass(frozen=True)
class RobotParams:
    """The robot body: what loads each wheel."""

    mass: float = field(default=1.5, metadata=_p(
        "kg", "-", "plausible small two-wheel magnetic climber (2 x 37D gearmotors ~0.45 kg, "
        "magnets, L298N board, base, cables)"))
    wheel_radius: float = field(default=0.03, metadata=_p(
        "m", "-", "plausible magnetic wheel with elastic band"))
    n_wheels: int = field(default=2, metadata=_p("-", "-", "paper section 2: two magnetic wheels"))
    inclination: float = field(default=math.pi / 2, metadata=_p(
        "rad", "-", "wall inclination from horizontal; pi/2 = vertical wall (paper's experiments)"))
    heading: float = field(default=0.0, metadata=_p(
        "rad", "-", "0 = climbing straight up; pi/2 = driving horizontally across the wall"))
    gravity: float = field(default=G0, metadata=_p("m/s^2", "-", "standard gravity"))
    magnet_force: float = field(default=30.0, metadata=_p(
        "N", "wheel", "normal magnetic force per wheel; 2 x 30 N holds 1.5 kg with friction "
        "coefficient 0.5 and safety factor 2"))
    rolling_resistance: float = field(default=0.01, metadata=_p(
        "-", "wheel", "rolling-resistance coefficient, rubber band on steel (plausible)"))

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"RobotParams.{f.name} = {v!r}: must be a finite number")
        for name in ("mass", "magnet_force", "rolling_resistance", "gravity"):
            if getattr(self, name) < 0:
                raise ValueError(f"RobotParams.{name} = {getattr(self, name)!r}: must be >= 0")
        if self.wheel_radius <= 0:
            raise ValueError("RobotParams.wheel_radius must be > 0")
        if int(self.n_wheels) != self.n_wheels or self.n_wheels < 1:
            raise ValueError("RobotParams.n_wheels must be a positive integer")

    @property
    def reflected_inertia(self) -> float:
        """m r^2 / n_wheels: the robot's mass seen as inertia at each wheel, kg m^2."""
        return self.mass * self.wheel_radius ** 2 / self.n_wheels

    @property
    def gravity_torque(self) -> float:
        """Wheel torque from gravity, N m; positive pulls towards negative theta (down)."""
        return (self.mass * self.gravity * math.sin(self.inclination) * math.cos(self.heading)
                * self.wheel_radius / self.n_wheels)

    @property
    def rolling_torque(self) -> float:
        """Magnetic-adhesion rolling resistance per wheel, N m (opposes motion)."""
        return self.rolling_resistance * self.magnet_force * self.wheel_radius


class PlantParams(NamedTuple):
    """Axes and robot; unpacks as ``Plant(*params)``."""

    axes: dict[str, AxisParams]
    robot: RobotParams


def for_reduced_model(A: float, B: float, robot: RobotParams | None = None, *,
                      static_duty: float = PAPER_TABLE1["static_duty"],
                      coulomb_duty: float = PAPER_COULOMB_DUTY,
                      stribeck_velocity_wheel: float = PAPER_STRIBECK_WHEEL,
                      **motor: Any) -> AxisParams:
    """Physical axis parameters whose undisturbed reduced model is exactly ``A/(s(s+B))``.

    ``motor`` overrides any other :class:`AxisParams` field (kt, ke, resistance, rotor_inertia,
    gear_ratio, gear_efficiency, encoder_cpr_motor, supply_voltage, bridge_drop).  The two free
    parameters are then solved for:

        load_inertia     = K_u / A - eta N^2 J_m - m r^2 / n
        viscous_friction = B J_w / (eta N^2) - Kt Ke / R

    Friction is given the way the paper measures it: break-away (static) and Coulomb friction in
    duty units, converted to motor-shaft torque at stall (duty * Kt (Vs - Vdrop) / R), and the
    Stribeck velocity at the wheel (times N at the motor).  Raises ValueError when the motor
    cannot give that (A, B): A above the bare motor + robot value, or B below pure back-EMF
    damping.
    """
    robot = RobotParams() if robot is None else robot
    for name, val in (("A", A), ("B", B)):
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            raise ValueError(f"{name} = {val!r}: must be a finite number")
    if A <= 0:
        raise ValueError(f"A = {A!r}: must be > 0")
    if B < 0:
        raise ValueError(f"B = {B!r}: must be >= 0")
    forbidden = {"viscous_friction", "load_inertia", "static_friction", "coulomb_friction",
                 "stribeck_velocity"} & motor.keys()
    if forbidden:
        raise TypeError(f"for_reduced_model derives {sorted(forbidden)}; pass them to AxisParams")
    base = AxisParams(**motor)
    n, eta = base.gear_ratio, base.gear_efficiency
    jw = base.duty_torque / A
    j_known = eta * n * n * base.rotor_inertia + robot.reflected_inertia
    load = jw - j_known
    if load < 0:
        raise ValueError(
            f"A = {A:g} is too large for this motor and robot: motor + robot inertia alone "
            f"({j_known:.4g} kg m^2) gives A = {base.duty_torque / j_known:.4g} at most")
    b = B * jw / (eta * n * n) - base.kt * base.ke / base.resistance
    if b < 0:
        b_min = base.kt * base.ke / base.resistance * eta * n * n / jw
        raise ValueError(
            f"B = {B:g} is below the back-EMF damping of this motor at that inertia "
            f"({b_min:.4g} 1/s): no non-negative viscous friction reproduces it")
    for name, val in (("static_duty", static_duty), ("coulomb_duty", coulomb_duty)):
        if not math.isfinite(val) or val < 0:
            raise ValueError(f"{name} = {val!r}: must be >= 0")
    if not math.isfinite(stribeck_velocity_wheel) or stribeck_velocity_wheel <= 0:
        raise ValueError("stribeck_velocity_wheel must be > 0")
    tm = base.duty_torque_motor
    return replace(base, load_inertia=load, viscous_friction=b,
                   static_friction=static_duty * tm, coulomb_friction=coulomb_duty * tm,
                   stribeck_velocity=stribeck_velocity_wheel * n)


def paper_robot(robot: RobotParams | None = None) -> PlantParams:
    """The paper's robot: axes ``left`` (A = 159, B = 11) and ``right`` (A = 260, B = 13)."""
    robot = RobotParams() if robot is None else robot
    axes = {name: for_reduced_model(PAPER_TABLE1[name]["A"], PAPER_TABLE1[name]["B"], robot)
            for name in ("left", "right")}
    return PlantParams(axes, robot)


def parameter_table(params: PlantParams | None = None) -> list[dict[str, str]]:
    """Rows (name, value per axis, unit, frame, source) documenting every parameter."""
    params = paper_robot() if params is None else params
    rows = []
    names = list(params.axes)
    for f in fields(AxisParams):
        vals = ", ".join(f"{k}={getattr(params.axes[k], f.name):.6g}" for k in names)
        rows.append({"name": f"AxisParams.{f.name}", "value": vals, **f.metadata})
    for f in fields(RobotParams):
        rows.append({"name": f"RobotParams.{f.name}", "value": f"{getattr(params.robot, f.name):.6g}",
                     **f.metadata})
    return rows
