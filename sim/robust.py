"""Monte Carlo campaigns: one design against many plausible robots (``climbgen robust``).

The design (the firmware) stays fixed; every robot's plant is the scenario's with parameters
drawn from the spread: per axis independently A and B (reduced model), the friction (static and
Coulomb duty together, one factor per axis), and per robot the payload and the wall inclination.
Robot ``i`` of a campaign with seed ``S`` draws from ``numpy.random.default_rng([S, i])``, so it
is the same robot whatever the number of robots, the chunking or the machine that runs it, and
it is written as a scenario file that ``climbgen sim --scenario FILE`` replays exactly.

Spread syntax (``--spread``): comma-separated ``KEY=VALUE``; ``A=20%`` uniform in
[0.8, 1.2] x nominal (also ``B``, ``friction``), ``payload=0..1kg`` uniform in kg,
``inclination=60..90`` uniform in degrees.  A key not given keeps the scenario's value.

Chunks of robots run as tasks (:func:`run_chunk`): on the local cores (processes) or on a Dask
cluster (``--scheduler``); the results are gathered in robot order, so they are identical.
"""

from __future__ import annotations

import re
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from climbgen.codegen import config
from climbgen.codegen.config import ConfigError
from climbgen.codegen.fault_data import names as fault_names
from climbgen.codegen.progress import Progress as _Progress

from . import batch
from . import params as plant_params
from .scenarios import PLANT_AXIS_KEYS, PlantSetup, Scenario, _encoder_input, _faults

DEFAULT_SPREAD = "A=20%,B=30%,friction=50%,payload=0..1kg"
RELATIVE = {"A": 100.0, "B": 100.0, "friction": 100.0}          # key: largest % (exclusive)
RANGES = {"payload": ("kg", 0.0, 20.0), "inclination": ("deg", 0.0, 90.0)}
#: the campaign's statistics, per axis (final error: its magnitude)
STAT_METRICS = ("max_abs_error_rad", "final_error_rad", "max_abs_u", "saturated_fraction")
PERCENTILES = (50, 95, 99)
WORST = 5                                    # worst robots listed (and written) per axis


@dataclass(frozen=True)
class Spread:
    """Relative half-widths (fractions) and absolute ranges of the drawn parameters."""

    relative: tuple[tuple[str, float], ...] = ()      # (key, fraction): A, B, friction
    ranges: tuple[tuple[str, float, float], ...] = ()  # (key, lo, hi): payload kg, inclination deg

    def rel(self, key: str) -> float | None:
        return dict(self.relative).get(key)

    def rng(self, key: str) -> tuple[float, float] | None:
        for k, lo, hi in self.ranges:
            if k == key:
                return lo, hi
        return None

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: f"+-{100 * v:g}%" for k, v in self.relative}
        for k, lo, hi in self.ranges:
            out[k] = f"{lo:g}..{hi:g} {RANGES[k][0]}"
        return out


def parse_spread(text: str) -> Spread:
    """``A=20%,B=30%,friction=50%,payload=0..1kg,inclination=60..90`` -> :class:`Spread`."""
    rel: dict[str, float] = {}
    rngs: dict[str, tuple[float, float]] = {}
    keys = [*RELATIVE, *RANGES]
    for item in [t.strip() for t in text.split(",")]:
        if not item:
            raise ConfigError("--spread", text, "empty item (KEY=VALUE, comma-separated)")
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or key not in keys:
            raise ConfigError("--spread", item, f"expected KEY=VALUE with KEY one of "
                              f"{', '.join(keys)}")
        if key in rel or key in rngs:
            raise ConfigError("--spread", item, f"{key} given twice")
        if key in RELATIVE:
            m = re.fullmatch(r"([0-9]+(?:\.[0-9]*)?)\s*%", value)
            if m is None or not float(m.group(1)) < RELATIVE[key]:
                raise ConfigError("--spread", item, f"{key} takes a relative spread P% with "
                                  f"0 <= P < {RELATIVE[key]:g} (uniform in nominal x "
                                  "[1 - P/100, 1 + P/100])")
            rel[key] = float(m.group(1)) / 100.0
        else:
            unit, lo_lim, hi_lim = RANGES[key]
            m = re.fullmatch(r"(-?[0-9]+(?:\.[0-9]*)?)\s*\.\.\s*(-?[0-9]+(?:\.[0-9]*)?)\s*"
                             + f"(?:{unit})?", value)
            if m is None:
                raise ConfigError("--spread", item, f"{key} takes a range LO..HI in {unit} "
                                  f"(e.g. {key}={'0..1kg' if unit == 'kg' else '60..90'})")
            lo, hi = float(m.group(1)), float(m.group(2))
            if not lo_lim <= lo <= hi <= hi_lim:
                raise ConfigError("--spread", item, f"{key} needs {lo_lim:g} <= LO <= HI <= "
                                  f"{hi_lim:g} {unit}")
            rngs[key] = (lo, hi)
    return Spread(tuple(rel.items()), tuple((k, lo, hi) for k, (lo, hi) in rngs.items()))


def load_faults(path: Path, scenario: Scenario) -> Scenario:
    """The scenario with the ``[[faults]]`` of a TOML file added (the same for every robot)."""
    src = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("--faults", src, f"cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--faults", src, f"malformed TOML: {exc}") from None
    unknown = set(data) - {"faults"}
    if unknown:
        raise ConfigError(sorted(unknown)[0], data[sorted(unknown)[0]],
                          "unknown key (a faults file holds [[faults]] tables only)", src)
    faults = scenario.faults + _faults(data.get("faults", []), src)
    for i, f in enumerate(faults):
        if f.at_s >= scenario.duration_s:
            raise ConfigError(f"faults[{i}].at_s", f.at_s, f"must be < duration_s = "
                              f"{scenario.duration_s:g} of scenario {scenario.name}", src)
    encoder = _encoder_input(None, faults, src)
    if encoder == "isr":
        raise ConfigError("faults", "shorted", "a shorted encoder needs ISR decoding, which "
                          "the batch co-simulation does not feed; use climbgen sim", src)
    return replace(scenario, faults=faults, encoder=encoder)


@dataclass(frozen=True)
class Robot:
    """One drawn robot: its index, its seed and its plant (a complete scenario)."""

    index: int
    seed: tuple[int, int]
    scenario: Scenario
    params: dict[str, float]


def nominal(spec: config.RobotSpec, scenario: Scenario) -> dict[str, dict[str, float]]:
    """Per axis the plant's nominal A, B, static and Coulomb duty (scenario overrides first)."""
    out = {}
    for ax in spec.axes:
        o = scenario.plant.overrides_for(ax.name)
        out[ax.name] = {"A": o.get("A", ax.A), "B": o.get("B", ax.B),
                        "static_duty": o.get("static_duty", plant_params.PAPER_TABLE1[
                            "static_duty"]),
                        "coulomb_duty": o.get("coulomb_duty", plant_params.PAPER_COULOMB_DUTY)}
    return out


def draw(spread: Spread, spec: config.RobotSpec, scenario: Scenario, seed: int,
         index: int) -> Robot:
    """Robot ``index`` of the campaign with ``seed`` (independent of every other robot)."""
    rng = np.random.default_rng([seed, index])
    nom = nominal(spec, scenario)
    overrides: list[tuple[str, str, float]] = []
    params: dict[str, float] = {}
    for ax in spec.axes:
        n = nom[ax.name]
        vals = dict(n)
        for key in ("A", "B"):
            p = spread.rel(key)
            if p is not None:
                vals[key] = n[key] * float(rng.uniform(1.0 - p, 1.0 + p))
        p = spread.rel("friction")
        if p is not None:
            f = float(rng.uniform(1.0 - p, 1.0 + p))
            vals["static_duty"] = n["static_duty"] * f
            vals["coulomb_duty"] = n["coulomb_duty"] * f
        for key in PLANT_AXIS_KEYS:
            overrides.append((ax.name, key, vals[key]))
            params[f"{ax.name}.{key}"] = vals[key]
    setup = scenario.plant
    payload, incl = setup.payload_kg, setup.inclination_deg
    r = spread.rng("payload")
    if r is not None:
        payload = float(rng.uniform(*r))
    r = spread.rng("inclination")
    if r is not None:
        incl = float(rng.uniform(*r))
    params.update(payload_kg=payload, inclination_deg=incl)
    plant = PlantSetup(disturbances=setup.disturbances, inclination_deg=incl,
                       heading_deg=setup.heading_deg, payload_kg=payload,
                       axis_overrides=tuple(overrides))
    name = f"{scenario.name}-robot-{index:05d}"[:64]
    sc = replace(scenario, name=name, plant=plant,
                 description=f"{scenario.name}, robot {index} of seed {seed}")
    return Robot(index, (seed, index), sc, params)


def check_spread(spread: Spread, spec: config.RobotSpec, scenario: Scenario) -> None:
    """Every robot the spread can draw must be a physical plant: test the corners."""
    nom = nominal(spec, scenario)
    pa, pb = spread.rel("A") or 0.0, spread.rel("B") or 0.0
    for ax in spec.axes:
        n = nom[ax.name]
        for fa in (1.0 - pa, 1.0 + pa):
            for fb in (1.0 - pb, 1.0 + pb):
                try:
                    plant_params.for_reduced_model(n["A"] * fa, n["B"] * fb)
                except ValueError as exc:
                    item = "A" if "A =" in str(exc).split(" is ")[0] else "B"
                    raise ConfigError("--spread", f"A={100 * pa:g}%,B={100 * pb:g}%",
                                      f"axis {ax.name} at A = {n['A'] * fa:.4g}, B = "
                                      f"{n['B'] * fb:.4g} has no physical plant ({item}: "
                                      f"{exc}); narrow the spread") from None


@dataclass(frozen=True)
class Chunk:
    """A task: robots [start, stop) of a campaign (everything a worker needs, picklable)."""

    start: int
    stop: int
    spread: Spread
    spec: config.RobotSpec
    plant_spec: config.RobotSpec | None
    scenario: Scenario
    seed: int
    feedforward: bool
    library: str | None = None       # the built firmware, if this machine has it already


def run_chunk(chunk: Chunk) -> tuple[int, dict[str, np.ndarray]]:
    """Run one chunk of robots in this process (builds the firmware once per machine)."""
    robots = [draw(chunk.spread, chunk.spec, chunk.scenario, chunk.seed, i)
              for i in range(chunk.start, chunk.stop)]
    m, _ = batch.run([r.scenario for r in robots], chunk.spec, None,
                     feedforward=chunk.feedforward, plant_spec=chunk.plant_spec,
                     library=None if chunk.library is None else Path(chunk.library))
    return chunk.start, m


def chunks(n: int, size: int, **kw: Any) -> list[Chunk]:
    return [Chunk(start=s, stop=min(n, s + size), **kw) for s in range(0, n, size)]


def execute(tasks: Sequence[Chunk], workers: int, scheduler: str | None,
            progress: Callable[[int], None] | None = None) -> dict[str, np.ndarray]:
    """Run the chunks (local processes, or the Dask cluster at ``scheduler``) and stack the
    results in robot order."""
    results: dict[int, dict[str, np.ndarray]] = {}

    def done(start: int, m: dict[str, np.ndarray]) -> None:
        results[start] = m
        if progress is not None:
            progress(sum(next(iter(r.values())).shape[0] for r in results.values()))

    if scheduler is not None:
        for start, m in _dask(tasks, scheduler):
            done(start, m)
    elif workers <= 1 or len(tasks) == 1:
        for t in tasks:
            done(*run_chunk(t))
    else:
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
            for fut in as_completed([pool.submit(run_chunk, t) for t in tasks]):
                done(*fut.result())
    order = sorted(results)
    return {k: np.concatenate([results[s][k] for s in order]) for k in results[order[0]]}


def _dask(tasks: Sequence[Chunk], scheduler: str) -> Iterable[tuple[int, dict]]:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise ConfigError("--scheduler", scheduler, "needs dask.distributed: pip install "
                          "'climbgen[dask]' (or dask[distributed])") from None
    try:
        client = Client(scheduler, timeout=30, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError("--scheduler", scheduler, f"no Dask scheduler there ({exc})") from None
    try:
        futures = client.map(run_chunk, list(tasks), pure=False)
        for fut in dask_completed(futures, loop=client.loop):
            yield fut.result()
    finally:
        client.close()


class Progress(_Progress):
    """The campaign's bar: ``robust: [###  ] done/total robots  elapsed s`` on a terminal."""

    def __init__(self, total: int, stream: Any = None, quiet: bool = False) -> None:
        super().__init__(total, "robust", "robots", stream, quiet)


def statistics(m: dict[str, np.ndarray], names: Sequence[str]) -> dict[str, Any]:
    """Per axis: percentiles and max of the campaign metrics, fault trips, the worst robots."""
    out: dict[str, Any] = {}
    for a, name in enumerate(names):
        ax: dict[str, Any] = {}
        for key in STAT_METRICS:
            v = m[key][:, a]
            if key == "final_error_rad":
                v = np.abs(v)
            ax[key] = {**{f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES},
                       "max": float(np.max(v)), "mean": float(np.mean(v))}
        codes = m["fault_code"][:, a].astype(int)
        kinds: dict[str, int] = {}
        for code in codes[codes != 0]:
            for k in fault_names(int(code)):
                kinds[k] = kinds.get(k, 0) + 1
        ax["fault_trips"] = int(np.count_nonzero(codes))
        ax["fault_trips_by_kind"] = dict(sorted(kinds.items()))
        order = np.argsort(-m["max_abs_error_rad"][:, a], kind="stable")[:WORST]
        ax["worst"] = [int(i) for i in order]
        out[name] = ax
    return out
