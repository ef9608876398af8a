"""The one robot.toml key table (codegen/config_keys.py): docs, defaults and range checks."""

from __future__ import annotations

import dataclasses

import pytest

from climbgen.codegen import config, config_keys
from climbgen.codegen.config import ConfigError
from climbgen.sim import scenarios
from fwbuild import ROOT

AX = {"A": 159.0, "B": 11.0, "counts_per_rev": 1200}
#: the scopes of robot.toml's keys that fill a spec field (stm32's are checked by stm32_map)
ROBOT_SCOPES = ("top", "axis", "both", "experiment")


@pytest.mark.parametrize("doc", ["README.md", "docs/faults.md"])
def test_docs_tables_are_the_rendering_of_the_table(doc: str) -> None:
    """`make docs-keys` rewrites them; a key, default or range edited in one place fails here."""
    text = (ROOT / doc).read_text(encoding="utf-8")
    assert config_keys.refresh(text) == text, f"run make docs-keys ({doc} drifted)"
    for name, files in config_keys.TABLE_FILES.items():
        if doc in files:
            assert config_keys.BEGIN.format(name=name) in text


def test_spec_defaults_are_the_table_defaults() -> None:
    """Every key with a default fills the spec field it names with exactly that value."""
    spec = config.paper_robot()
    ax = spec.axes[0]
    seen = 0
    for k in config_keys.KEYS:
        if k.default is None or not k.attr or k.scope not in ROBOT_SCOPES:
            continue
        owner = {"top": spec, "axis": ax, "both": ax.faults,
                 "experiment": spec.experiment}[k.scope]
        if k.name == "pole":
            assert ax.pole == k.default
        else:
            assert getattr(owner, k.attr) == k.default, k.name
        seen += 1
    fields = {f.name for cls in (config.FaultSpec, config.ExperimentSpec)
              for f in dataclasses.fields(cls)}
    assert seen >= 30 and fields <= {k.attr for k in config_keys.KEYS} | {"reactions"}
    assert config.FaultSpec().reaction("STALL") == "hold"


def _spec(scope: str, name: str, value: object) -> config.RobotSpec:
    if scope == "axis":
        return config.from_mapping({"axes": {"left": {**AX, "max_speed_rad_s": 1.0, name: value}}},
                                   "t.toml")
    if scope == "experiment":
        return config.from_mapping({"axes": {"left": AX}, "experiment": {name: value}}, "t.toml")
    return config.from_mapping({name: value, "axes": {"left": AX}}, "t.toml")


def _ranged(scopes: tuple[str, ...]) -> list[config_keys.Key]:
    return [k for k in config_keys.KEYS if k.scope in scopes and k.kind in ("number", "integer")
            and (k.lo is not None or k.high(0.001) is not None) and not k.range_doc]


RANGED = _ranged(ROBOT_SCOPES)


@pytest.mark.parametrize("k", RANGED, ids=[f"{k.scope}.{k.name}" for k in RANGED])
def test_each_range_limit_is_the_checked_one(k: config_keys.Key) -> None:
    """On each side of each limit of the table: the value inside is accepted, the one outside
    gets the one-line message naming the field, the value and the limit."""
    step = 1 if k.kind == "integer" else 1e-9
    hi = k.high(0.001)
    field = {"axis": "axes.left.", "experiment": "experiment."}.get(k.scope, "") + k.name
    for limit, inside, outside in ((k.lo, k.lo + (step if k.lo_open else 0), k.lo - (
            0 if k.lo_open else step)) if k.lo is not None else (None, None, None),
                                   (hi, hi, hi + step * max(1.0, abs(hi)))
                                   if hi is not None else (None, None, None)):
        if limit is None:
            continue
        _spec(k.scope if k.scope != "both" else "top", k.name, inside)
        with pytest.raises(ConfigError) as err:
            _spec(k.scope if k.scope != "both" else "top", k.name, outside)
        assert err.value.field == field and err.value.value == outside
        assert f"{limit:g}" in err.value.limit, (k.name, err.value.limit)


# ---- the scenario file's and [stm32]'s keys: the same table ----------------------------------

SCENARIO_SCOPES = ("scenario", "plant", "plant_axis", "move", "fault")
MOVE = {"target_rad": 1.0, "duration_s": 1e-9}   # fits inside the shortest duration_s


def _scenario(scope: str, name: str, value: object,
              fault: dict[str, object] | None = None) -> scenarios.Scenario:
    """A minimal scenario file with ``name = value`` in a table of ``scope``."""
    data: dict[str, object] = {"duration_s": 3600.0, "moves": [dict(MOVE)]}
    one = {name: value}
    if scope == "scenario":
        data.update(one)
    elif scope == "plant":
        data["plant"] = one
    elif scope == "plant_axis":
        data["plant"] = {"axes": {"left": one}}
    elif scope == "move":
        data["moves"] = [{**MOVE, **one}]
    else:
        data["faults"] = [{**(fault or {"kind": "stall", "axis": "left", "at_s": 0.1}), **one}]
    return scenarios.from_mapping(data, "s.toml", "s")


#: the fault table a key needs: its kind (and mode)
_FAULT_FOR = {"jump_counts": {"kind": "encoder_lost", "axis": "left", "at_s": 0.1, "mode": "jump"},
              "torque_nm": {"kind": "tracking", "axis": "left", "at_s": 0.1}}
#: event times must also fall inside the scenario (at_s < duration_s): checked in BAD below
SCENARIO_RANGED = [k for k in _ranged(SCENARIO_SCOPES) if k.name not in ("at_s", "start_s")]


@pytest.mark.parametrize("k", SCENARIO_RANGED, ids=[f"{k.scope}.{k.name}" for k in SCENARIO_RANGED])
def test_each_scenario_range_limit_is_the_checked_one(k: config_keys.Key) -> None:
    """As for robot.toml: inside each limit accepted, outside the one-line message."""
    step = 1 if k.kind == "integer" else 1e-9
    field = config_keys.PREFIXES[k.scope].replace("<name>", "left").replace("[]", "[0]") + k.name
    fault = _FAULT_FOR.get(k.name)
    for limit, inside, outside in ((k.lo, k.lo + (step if k.lo_open else 0),
                                    k.lo - (0 if k.lo_open else step)),
                                   (k.hi, k.hi, k.hi + step * max(1.0, abs(k.hi or 0)))):
        if limit is None:
            continue
        _scenario(k.scope, k.name, inside, fault)
        with pytest.raises(ConfigError) as err:
            _scenario(k.scope, k.name, outside, fault)
        assert err.value.field == field and err.value.value == outside
        assert f"{limit:g}" in err.value.limit, (k.name, err.value.limit)


def test_scenario_defaults_are_the_table_defaults() -> None:
    """The dataclasses' defaults are the table's (a scenario file without the key gets them)."""
    owners = {"scenario": scenarios.Scenario, "plant": scenarios.PlantSetup,
              "move": scenarios.Move, "fault": scenarios.Fault}
    seen = 0
    for k in config_keys.KEYS:
        if k.scope in owners and k.default is not None:
            assert owners[k.scope].__dataclass_fields__[k.name].default == k.default, k.name
            seen += 1
    assert seen == 8
    sc = _scenario("scenario", "name", "x")
    assert sc.plant == scenarios.PlantSetup() and sc.moves[0].dwell_s == 0.0


#: one bad value of every key of the scenario file: (scope, key, value, field, words of the
#: message); a fault key's table is _FAULT_FOR's or a stall
BAD = [
    ("scenario", "name", "../x", "name", "plain file name"),
    ("scenario", "description", 5, "description", "non-empty string"),
    ("scenario", "duration_s", 0, "duration_s", "must be > 0"),
    ("scenario", "feedforward", "yes", "feedforward", "true or false"),
    ("scenario", "encoder", "spi", "encoder", "one of counter | isr"),
    ("scenario", "plant", 3, "plant", "must be a table"),
    ("scenario", "moves", [], "moves", "at least one [[moves]]"),
    ("scenario", "faults", {}, "faults", "must be a list"),
    ("plant", "disturbances", 1, "plant.disturbances", "true or false"),
    ("plant", "inclination_deg", 91, "plant.inclination_deg", "<= 90"),
    ("plant", "heading_deg", -361, "plant.heading_deg", ">= -360"),
    ("plant", "payload_kg", "1", "plant.payload_kg", "must be a number"),
    ("plant", "axes", 3, "plant.axes", "must be a table of"),
    ("plant_axis", "A", 0, "plant.axes.left.A", "must be > 0"),
    ("plant_axis", "B", -1, "plant.axes.left.B", ">= 0"),
    ("plant_axis", "static_duty", 0.6, "plant.axes.left.static_duty", "<= 0.5"),
    ("plant_axis", "coulomb_duty", float("inf"), "plant.axes.left.coulomb_duty", "finite"),
    ("move", "target_rad", 6000, "moves[0].target_rad", "<= 5000"),
    ("move", "duration_s", 0, "moves[0].duration_s", "must be > 0"),
    ("move", "dwell_s", -1, "moves[0].dwell_s", ">= 0"),
    ("move", "axis", 3, "moves[0].axis", "axis name"),
    ("move", "start_s", 3600.0, "moves[0].start_s", "< duration_s"),
    ("fault", "kind", "melt", "faults[0].kind", "one of stall | encoder_lost"),
    ("fault", "axis", 1, "faults[0].axis", "axis name"),
    ("fault", "at_s", -1, "faults[0].at_s", ">= 0"),
    ("fault", "until_s", 0.05, "faults[0].until_s", "must be > at_s = 0.1"),
    ("fault", "clear_s", 4000, "faults[0].clear_s", "<= 3600"),
    ("fault", "mode", "sideways", "faults[0].mode", "one of freeze | jump"),
    ("fault", "jump_counts", 0, "faults[0].jump_counts", "nonzero integer"),
    ("fault", "torque_nm", 21, "faults[0].torque_nm", "<= 20"),
]


@pytest.mark.parametrize("scope, name, value, field, words", BAD,
                         ids=[f"{b[0]}.{b[1]}" for b in BAD])
def test_one_bad_value_of_each_scenario_key(scope: str, name: str, value: object, field: str,
                                            words: str) -> None:
    fault = _FAULT_FOR.get(name) or ({"kind": "encoder_lost", "axis": "left", "at_s": 0.1}
                                     if name == "mode" else None)
    with pytest.raises(ConfigError) as err:
        _scenario(scope, name, value, fault)
    assert err.value.field == field and err.value.value == value
    assert words in err.value.limit and err.value.source == "s.toml", err.value.limit


def test_every_scenario_key_has_a_bad_value_test() -> None:
    assert {(b[0], b[1]) for b in BAD} == {(k.scope, k.name) for k in config_keys.KEYS
                                           if k.scope in SCENARIO_SCOPES}


#: one bad value of every [stm32] key (family G0): (key path, value, field, words)
STM32_BAD = [
    (("pwm_timer",), "TIM9", "stm32.G0.pwm_timer", "not a timer of G0"),
    (("axes",), 3, "stm32.G0.axes", "must be a table"),
    (("axes", "left", "pwm_pin"), "PB15", "stm32.G0.axes.left.pwm_pin",
     "not a TIM1 channel pin on G0"),
    (("axes", "left", "encoder_timer"), "TIM1", "stm32.G0.axes.left.encoder_timer",
     "not an encoder timer on G0 besides pwm_timer TIM1"),
    (("axes", "left", "encoder_pins"), ["PA0"], "stm32.G0.axes.left.encoder_pins",
     "a list of two pin names"),
    (("axes", "left", "dir_pins"), ["PA13", "PB13"], "stm32.G0.axes.left.dir_pins[0]",
     "PA13 is reserved on G0: SWDIO"),
    (("colour",), "red", "stm32.G0.colour", "unknown key (known: pwm_timer, axes)"),
]


@pytest.mark.parametrize("path, value, field, words", STM32_BAD,
                         ids=[".".join(b[0]) for b in STM32_BAD])
def test_one_bad_value_of_each_stm32_key(path: tuple[str, ...], value: object, field: str,
                                         words: str) -> None:
    table: object = value
    for part in reversed(path):
        table = {part: table}
    with pytest.raises(ConfigError) as err:
        config.from_mapping({"axes": {"left": AX}, "stm32": {"G0": table}}, "t.toml")
    assert err.value.field == field and words in err.value.limit, err.value.limit
    assert {p[-1] for p, *_ in STM32_BAD} >= set(config_keys.names("stm32")) | set(
        config_keys.names("stm32_axis"))
