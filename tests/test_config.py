"""Robot description: defaults, TOML files, overrides, and every bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from climbgen.codegen import config
from climbgen.codegen.config import ConfigError


def test_paper_robot_is_table_1() -> None:
    spec = config.paper_robot()
    assert spec.ts_s == 0.001
    assert [(a.name, a.A, a.B, a.counts_per_rev, a.pole) for a in spec.axes] == [
        ("left", 159.0, 11.0, 1200, -50.0), ("right", 260.0, 13.0, 1200, -50.0)]
    assert spec.discretization == "tustin"


def test_toml_any_axes_and_per_axis_pole(tmp_path: Path) -> None:
    f = tmp_path / "robot.toml"
    f.write_text('ts = 0.002\n[axes.front]\nA = 100\nB = 5\ncounts_per_rev = 2048\npole = -30\n'
                 '[axes.back]\nA = 200.5\nB = 0\ncounts_per_rev = 4096\n'
                 '[axes.mid]\nA = 50\nB = 2\ncounts_per_rev = 512\n')
    spec = config.load(f)
    assert [a.name for a in spec.axes] == ["front", "back", "mid"]
    assert spec.ts_s == 0.002
    assert spec.axis("front").pole == -30.0
    assert spec.axis("back").pole == config.DEFAULT_POLE
    over = config.override(spec, pole=-20.0, ts=0.001, discretization="exact")
    assert {a.pole for a in over.axes} == {-20.0}
    assert over.ts_s == 0.001 and over.discretization == "exact"


BAD = [
    ('ts = 0\n', "ts", "> 0"),
    ('ts = -1\n', "ts", "> 0"),
    ('ts = "x"\n', "ts", "number"),
    ('pole = 0\n', "pole", "< 0"),
    ('pole = 3\n', "pole", "< 0"),
    ('pole = -500\n', "pole", "too fast"),
    ('pole = "fast"\n', "pole", "number"),
    ('colour = 1\n', "colour", "unknown key"),
    ('discretization = "euler"\n', "discretization", "tustin"),
    ('[axes.left]\nA = 0\nB = 1\ncounts_per_rev = 1200\n', "axes.left.A", "> 0"),
    ('[axes.left]\nA = -5\nB = 1\ncounts_per_rev = 1200\n', "axes.left.A", "> 0"),
    ('[axes.left]\nA = 5\nB = -1\ncounts_per_rev = 1200\n', "axes.left.B", ">= 0"),
    ('[axes.left]\nA = 5\nB = 1\n', "axes.left.counts_per_rev", "missing"),
    ('[axes.left]\nA = 5\nB = 1\ncounts_per_rev = 12.5\n', "axes.left.counts_per_rev", "integer"),
    ('[axes.left]\nA = 5\nB = 1\ncounts_per_rev = 1200\nwheel = 3\n', "axes.left.wheel",
     "unknown key"),
    ('[axes.Left]\nA = 5\nB = 1\ncounts_per_rev = 1200\n', "axes.Left", "axis names"),
    ('[axes.left]\nA = true\nB = 1\ncounts_per_rev = 1200\n', "axes.left.A", "number"),
    ('[axes.left]\nA = nan\nB = 1\ncounts_per_rev = 1200\n', "axes.left.A", "finite"),
    ('x = [1,\n', "--config", "malformed TOML"),
    ('ts = 0.001\n', "axes", "at least one"),
]


@pytest.mark.parametrize("text,field,limit", BAD)
def test_bad_config_names_field_value_and_limit(tmp_path: Path, text: str, field: str,
                                                limit: str) -> None:
    f = tmp_path / "robot.toml"
    if "axes" not in text and field not in ("axes", "--config"):
        text += '[axes.left]\nA = 5\nB = 1\ncounts_per_rev = 1200\n'
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        config.load(f)
    assert info.value.field == field
    assert limit in str(info.value)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        config.load(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="directory"):
        config.load(tmp_path)


def test_pole_limit_follows_ts() -> None:
    spec = config.paper_robot()
    assert config.override(spec, pole=-200.0).axes[0].pole == -200.0
    with pytest.raises(ConfigError, match="-100"):
        config.override(spec, pole=-150.0, ts=0.002)
