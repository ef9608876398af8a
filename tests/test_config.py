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


@pytest.mark.parametrize("ts,ticks", [(1e-5, 252), (1e-4, 240), (0.001, 24), (0.004, 6)])
def test_default_model_window_follows_ts(ts: float, ticks: int) -> None:
    """Without fault_model_time_s the window is 0.024 s moved into 2 ... 252 ticks of ts, so
    every allowed --ts passes the window check (the paper design keeps its 24 ticks)."""
    spec = config.override(config.paper_robot(), ts=ts, pole=-1.0)
    f = spec.axes[0].faults
    assert f.model_time_s is None
    assert config.fault_ticks(f.model_window_s(ts), ts) == ticks
    assert config.fault_ticks(f.model_window_s(0.05), 0.05) == 2      # 0.024 s: 0 ticks


def test_explicit_model_window_is_checked_against_ts(tmp_path: Path) -> None:
    """A window the user set keeps its value; a --ts that makes it too long is the one-line
    error naming the key."""
    f = tmp_path / "robot.toml"
    f.write_text("fault_model_time_s = 0.024\n[axes.left]\nA = 5\nB = 1\ncounts_per_rev = 1200\n")
    spec = config.load(f)
    assert spec.axes[0].faults.model_window_s(spec.ts_s) == 0.024
    with pytest.raises(ConfigError, match="255 ticks") as info:
        config.override(spec, ts=1e-5, pole=-1.0)
    assert info.value.field == "axes.left.fault_model_time_s"


@pytest.mark.parametrize("ts, bandwidth", [(0.001, 50.0), (0.004, 50.0), (0.005, 40.0),
                                           (0.05, 4.0)])
def test_default_model_bandwidth_follows_ts(ts: float, bandwidth: float) -> None:
    """Without fault_model_bandwidth_rad_s the bandwidth is 50 rad/s limited to 0.2/ts, so a
    slow --ts passes its check (the paper design keeps 50 rad/s); a value the user set that a
    --ts makes too fast is the one-line error naming the key."""
    spec = config.override(config.paper_robot(), ts=ts, pole=-0.1 / ts)
    f = spec.axes[0].faults
    assert f.model_bandwidth_rad_s is None
    assert f.model_bandwidth(ts) == pytest.approx(bandwidth)


def test_explicit_model_bandwidth_is_checked_against_ts(tmp_path: Path) -> None:
    """fault_model_bandwidth_rad_s = 50 is kept at 1 ms and refused at ts = 5 ms (0.2/ts)."""
    f = tmp_path / "robot.toml"
    f.write_text("fault_model_bandwidth_rad_s = 50\n[axes.left]\nA = 5\nB = 1\n"
                 "counts_per_rev = 1200\n")
    spec = config.load(f)
    assert spec.axes[0].faults.model_bandwidth(spec.ts_s) == 50.0
    with pytest.raises(ConfigError, match="0.2/ts") as info:
        config.override(spec, ts=0.005, pole=-20.0)
    assert info.value.field == "axes.left.fault_model_bandwidth_rad_s"
