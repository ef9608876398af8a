"""The measured numbers README.md and docs/faults.md state, against a fresh measurement.

Every number below is read from the text (tests/claims.py) and compared with the run of this
session (the session-wide ``paper_run`` co-simulations that tests/test_cosim.py and
tests/test_faults.py use too, and the design data of ``paper_data``): the measurement rounded
to the stated digits must be the stated number.  A change of the controller, the plant or the
fault detection that moves a claimed number fails here until the text says what the code does.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import pytest

from climbgen.codegen import config, fault_data
from climbgen.sim import scenarios

from claims import check, find, numbers, table_rows, text
from test_faults import INJECTED, _detectable, _first, _margins

pytestmark = pytest.mark.slow  # reads the closed-loop co-simulations

COUNT = 2 * math.pi / 1200                   # rad per count
AXES = ("left", "right")
PAPER = ("case1-bezier", "case1-step", "case2", "case3")
Run = Callable[..., tuple[Any, dict]]


def _both(cell: str) -> list[str]:
    """"0.68 / 0.65 counts" -> both numbers; "1.0" (one for both axes) -> twice."""
    got = numbers(cell)
    return got * 2 if len(got) == 1 else got


def test_readme_cosimulation_table(paper_run: Run) -> None:
    bad = []
    for name in PAPER:
        (row,) = table_rows("README.md", name)
        _, axes, err, umax, sat, notes = row
        m = paper_run(name)[1]
        assert axes == "left / right", row
        if name != "case1-step":           # the step's error is the step itself
            bad += check("README", f"{name} max |error| (counts)", _both(err),
                         [m[a]["max_abs_error_rad"] / COUNT for a in AXES])
        bad += check("README", f"{name} max |u|", _both(umax), [m[a]["max_abs_u"] for a in AXES])
        bad += check("README", f"{name} saturated (%)", _both(sat),
                     [100 * m[a]["saturated_fraction"] for a in AXES])
        if name == "case3":
            bad += check("README", "case3 ends (counts)", numbers(notes)[:2],
                         [m[a]["final_error_rad"] / COUNT for a in AXES])
        if name == "case1-step":
            assert notes == "never below 0 counts, overshoot < 0.01 count", notes
            assert all(m[a]["min_position_rad"] >= 0 and m[a]["overshoot_rad"] < 0.01 * COUNT
                       for a in AXES), m
    m = paper_run("case1-bezier")[1]["left"]
    bad += check("README", "case1-bezier left falls behind (rad)",
                 find(text("README.md"), r"falls ([0-9.]+) rad behind"), [m["max_abs_error_rad"]])
    assert not bad, "\n".join(bad)


def test_readme_no_feedforward_lag_and_command_noise(paper_run: Run, paper_data: dict) -> None:
    readme = text("README.md")
    noff = paper_run("case2", feedforward=False)[1]
    rad, counts = find(readme, r"measured: ([0-9.]+) rad \(([0-9]+) counts\) on both wheels")
    bad = []
    for a in AXES:
        bad += check("README", f"no-feedforward lag, {a}", [rad, counts],
                     [noff[a]["max_abs_error_rad"], noff[a]["max_abs_error_rad"] / COUNT])
    case3 = paper_run("case3")[1]
    got = find(readme, r"on case3 ([0-9.]+) / ([0-9.]+) PWM measured against ([0-9.]+) / "
                       r"([0-9.]+) predicted")
    bad += check("README", "case3 u_noise_rms measured / predicted", got,
                 [case3[a]["u_noise_rms"] for a in AXES]
                 + [paper_data["axes"][a]["u_noise"]["rms_hp_pwm"] for a in AXES])
    emulate = find(readme, r"\(co-simulation ([0-9.]+) / ([0-9.]+)\), case3 [0-9.]+ / [0-9.]+ "
                           r"counts \(([0-9.]+) / ([0-9.]+)\)")
    bad += check("README", "co-simulation case2 / case3 beside the emulation", emulate,
                 [paper_run(n)[1][a]["max_abs_error_rad"] / COUNT
                  for n in ("case2", "case3") for a in AXES])
    assert not bad, "\n".join(bad)


def test_readme_margins_and_poles(paper_data: dict) -> None:
    """The paragraph on the paper robot's margins, ranges and noise, and the Tustin poles:
    deterministic numbers of design.json."""
    readme = text("README.md")
    ax = [paper_data["axes"][a] for a in AXES]
    mg = [a["margins"] for a in ax]
    noise = [a["u_noise"] for a in ax]
    claims = [
        (r"gain margins ([-−0-9.]+) / \+([0-9.]+) dB \(left\) and ([-−0-9.]+) / \+([0-9.]+) dB "
         r"\(right\)", "gain margins (dB)", [x for m in mg for x in m["gain_margin_db"]]),
        (r"phase margin ([0-9.]+)° / ([0-9.]+)° at ([0-9]+) rad/s", "phase margin, crossover",
         [mg[0]["phase_margin_deg"], mg[1]["phase_margin_deg"], mg[0]["crossover_rad_s"]]),
        (r"delay margin ([0-9.]+) / ([0-9.]+) ms \(about ([0-9]+) ticks\)", "delay margin",
         [1e3 * mg[0]["delay_margin_s"], 1e3 * mg[1]["delay_margin_s"],
          mg[0]["delay_margin_ticks"]]),
        (r"modulus margin ([0-9.]+); stable", "modulus margin", [mg[0]["modulus_margin"]]),
        (r"stable for A ×\[([0-9.]+), ([0-9.]+)\] / ×\[([0-9.]+), ([0-9.]+)\]", "stable A range",
         [x for a in ax for x in a["robust_A_factor"]]),
        (r"damping ≥ 0.5 for A ×\[([0-9.]+), ([0-9.]+)\] / ×\[([0-9.]+), ([0-9.]+)\]",
         "damped A range", [x for a in ax for x in a["damped_A_factor"]]),
        (r"command noise ([0-9.]+) / ([0-9.]+) PWM RMS \(([0-9]+) / ([0-9]+) PWM steps of 799\), "
         r"worst-case peak ([0-9.]+) / ([0-9.]+) PWM", "command noise",
         [n["rms_pwm"] for n in noise] + [n["rms_pwm_steps"] for n in noise]
         + [n["peak_pwm"] for n in noise]),
    ]
    bad = []
    for pattern, claim, measured in claims:
        bad += check("README", claim, find(readme, pattern), measured)
    for m in mg[1:]:                          # one number stated for both axes
        bad += check("README", "crossover (right)", ["67"], [m["crossover_rad_s"]])
        bad += check("README", "modulus margin (right)", ["0.70"], [m["modulus_margin"]])
        bad += check("README", "delay margin ticks (right)", ["12"], [m["delay_margin_ticks"]])
    poles = sorted(ax[0]["closed_loop_poles_s"], key=lambda p: (p[0], p[1]))
    got = find(readme, r"into ([-−0-9.]+) ± ([0-9.]+)j and ([-−0-9.]+) ± ([0-9.]+)j rad/s")
    bad += check("README", "Tustin closed-loop poles (left)", got,
                 [poles[0][0], abs(poles[0][1]), poles[-1][0], abs(poles[-1][1])])
    assert not bad, "\n".join(bad)


def _fault_run(paper_run: Run, name: str) -> dict[str, Any]:
    """What the fault tables state of one injected scenario, measured."""
    trace, m = paper_run(name)
    axis, kind, _ = INJECTED[name]
    a = trace.axes[axis]
    (fault,) = scenarios.FAULT_BUILTIN[name].faults
    k0 = int(round(fault.at_s / 1e-3))
    det = _first(lambda k: a.fault[k] != 0, 0, len(a.fault))
    t = {x["name"]: x for x in fault_data.fault_data(config.paper_robot())["axes"]}[axis]
    when = _detectable(kind, a, t, k0)
    return {"axis": axis, "at_s": fault.at_s, "detected_s": m[axis]["fault_detected_s"],
            "names": m[axis]["fault_names"], "latency_ms": 1e3 * m[axis]["fault_latency_s"],
            "from_detectable_ms": float(det - when),          # ticks of 1 ms
            "travel_rad": a.angle_rad[det] - a.angle_rad[k0],
            "slide_rad": a.angle_rad[-1] - a.angle_rad[det]}


def test_fault_tables(paper_run: Run) -> None:
    """README "Faults" and docs/faults.md: detection times, latencies, travel, the slide of a
    braked wheel, and the paper scenarios' distance to every threshold."""
    runs = {name: _fault_run(paper_run, name) for name in INJECTED}
    bad = []
    for name, r in runs.items():
        (row,) = table_rows("README.md", name + " (")
        assert row[1] == r["names"][0], (row, r["names"])
        bad += check("README", f"{name} detected after the injection (ms)", numbers(row[2])[:1],
                     [r["latency_ms"]])
        (doc,) = table_rows("docs/faults.md", f"`{name}`")
        _, axis, at, det, code, from_inj, from_def, travel = doc
        assert (axis, code) == (r["axis"], r["names"][0]), doc
        stated = [numbers(c)[0] for c in (at, det, from_inj, from_def)]
        bad += check("docs/faults.md", f"{name} at / detected / latencies", stated,
                     [r["at_s"], r["detected_s"], r["latency_ms"], r["from_detectable_ms"]])
        if numbers(travel):
            bad += check("docs/faults.md", f"{name} travel before detection (rad)",
                         numbers(travel)[:1], [r["travel_rad"]])
        else:
            assert abs(r["travel_rad"]) < 1e-9, (name, r["travel_rad"])
    faults_md = text("docs/faults.md")
    slide = find(faults_md, r"([-−0-9.]+) rad in the 1.2 s after the jump fault, ([-−0-9.]+) rad "
                            r"after the shorted encoder, ([-−0-9.]+) rad with the 0.5 N m load")
    bad += check("docs/faults.md", "braked wheel slides", slide,
                 [runs[n]["slide_rad"] for n in ("fault-encoder-jump", "fault-encoder-shorted",
                                                 "fault-tracking")])
    bad += check("docs/faults.md", "frozen encoder travel",
                 find(faults_md, r"\(([0-9.]+) rad before the 0.2 s stall time ends\)"),
                 [runs["fault-encoder-lost"]["travel_rad"]])
    bad += check("docs/faults.md", "reversed encoder travel",
                 find(faults_md, r"runs away for the runaway time\*\* \(([0-9.]+) rad at 0.2 s\)"),
                 [runs["fault-encoder-reversed"]["travel_rad"]])
    assert not bad, "\n".join(bad)


def test_distance_to_the_thresholds(paper_run: Run, paper_data: dict) -> None:
    """docs/faults.md's table of the largest timer values in the paper's four scenarios and
    the README's summary of it (integers: exact)."""
    t = {x["name"]: x for x in paper_data["faults"]["axes"]}
    peaks = {(n, a): _margins(paper_run(n)[0].axes[a], t[a]) for n in PAPER for a in AXES}
    bad = []
    for name in PAPER:
        (row,) = table_rows("docs/faults.md", name)
        _, axes, stall, runaway, tracking, step = row
        assert axes == "left / right", row
        against, back = runaway.split(",")
        bad += check("docs/faults.md", f"{name} stall ticks", numbers(stall)[:2],
                     [peaks[name, a]["stall_ticks"] for a in AXES])
        bad += check("docs/faults.md", f"{name} runaway ticks, counts against",
                     numbers(against)[:2] + numbers(back)[:1],
                     [peaks[name, a]["runaway_ticks"] for a in AXES]
                     + [max(peaks[name, a]["runaway_back_counts"] for a in AXES)])
        bad += check("docs/faults.md", f"{name} tracking ticks", numbers(tracking)[:2],
                     [peaks[name, a]["tracking_ticks"] for a in AXES])
        bad += check("docs/faults.md", f"{name} largest step", numbers(step)[:1],
                     [max(peaks[name, a]["jump_counts"] for a in AXES)])
    readme = text("README.md")
    stall, tracking = find(readme, r"largest stall timer ([0-9]+) of 200 ticks, tracking "
                                   r"([0-9]+) of 500")
    bad += check("README", "largest stall / tracking timer", [stall, tracking],
                 [max(p["stall_ticks"] for p in peaks.values()),
                  max(p["tracking_ticks"] for p in peaks.values())])
    window = find(text("docs/faults.md"), r"window after ([0-9]+) ms \(left\) and ([0-9]+) ms "
                                          r"\(right\)")
    bad += check("docs/faults.md", "case1-step leaves the stall window (ms)", window,
                 [peaks["case1-step", a]["stall_ticks"] for a in AXES])
    assert not bad, "\n".join(bad)


def test_identify_doc_quotes_the_paper_case2(paper_run: Run) -> None:
    """docs/identify.md quotes the paper design's case 2 (the true values, min_duty 0) twice."""
    m = paper_run("case2")[1]
    measured = [m[a]["max_abs_error_rad"] / COUNT for a in AXES]
    doc = text("docs/identify.md")
    (row,) = table_rows("docs/identify.md", "vertical wall (case 2 as in the paper)")
    bad = check("docs/identify.md", "case 2 without min_duty", numbers(row[1]), measured)
    bad += check("docs/identify.md", "case 2 with the true values",
                 find(doc, r"counts \(([0-9.]+) / ([0-9.]+) with the true values\)"), measured)
    assert not bad, "\n".join(bad)
