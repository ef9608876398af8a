"""The one robot.toml key table (codegen/config_keys.py): docs, defaults and range checks."""

from __future__ import annotations

import dataclasses

import pytest

from climbgen.codegen import config, config_keys
from climbgen.codegen.config import ConfigError
from fwbuild import ROOT

AX = {"A": 159.0, "B": 11.0, "counts_per_rev": 1200}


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
        if k.default is None or not k.attr:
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


RANGED = [k for k in config_keys.KEYS if k.kind in ("number", "integer")
          and (k.lo is not None or k.high(0.001) is not None)]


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
