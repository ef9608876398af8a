"""Bad-input matrix: every subcommand (generate, sim, identify) against bad flags, configs,
scenarios, logs and output paths, through the real entry point in a subprocess.

Each case must end in exactly one line ``climbgen: error: ...`` on stderr that names the
field, the value and the limit (its needles), the documented exit status (2 bad input, 1 an
output that cannot be written), nothing on stdout, no traceback, and it must leave everything
untouched: each case runs in its own directory holding an existing firmware tree, an existing
co-simulation result and an existing robot.toml + plot, which are snapshotted before and
compared after (byte for byte, no file added or removed anywhere in the directory).

The cases run in two forked worker processes that imported the CLI once (each case calls
``climbgen.cli.main(argv)``, the function behind the ``climbgen`` console script, in its own
directory, with stdout and stderr captured and any escaping exception printed as the
interpreter would); three of them also run as real ``python -m climbgen`` subprocesses, which
must give the very same exit status and output.  The tests then check one case each.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing
import os
import shutil
import subprocess
import sys
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import fwbuild
from climbgen.codegen import config
from conftest import ROOT

pytestmark = pytest.mark.slow  # real subprocesses of every subcommand

ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
AX = "[axes.left]\nA = 159\nB = 11\ncounts_per_rev = 1200\n"
STEP = "[[moves]]\ntarget_rad = 1\nduration_s = 0.5\n"
ROBOT_TOML = "pole = -45\n" + AX + "[axes.right]\nA = 260\nB = 13\ncounts_per_rev = 1200\n"
LOG_OK_HEADER = "t,ref,pos,u\n" + "".join(f"{k * 0.001:.3f},0,0,0\n" for k in range(600))


@dataclass(frozen=True)
class Case:
    """argv uses GEN (existing firmware tree), SIM (existing sim results), ID (robot.toml and
    fit.png directory) and W (scratch inputs); ``files`` are written into W first."""

    argv: tuple[str, ...]
    needles: tuple[str, ...]
    rc: int = 2
    files: dict[str, str | bytes] = field(default_factory=dict)
    links: dict[str, str] = field(default_factory=dict)     # symlinks in W: name -> target
    env: dict[str, str] = field(default_factory=dict)       # environment of the call


def toml(text: str) -> dict[str, str | bytes]:
    return {"in.toml": text}


CASES: dict[str, Case] = {
    # ---- generate: flags ----
    "gen --pole 0": Case(("--pole", "0", "--out", "GEN"), ("--pole = 0.0", "must be < 0")),
    "gen --pole nan": Case(("--pole", "nan", "--out", "GEN"), ("--pole = nan", "finite")),
    "gen --pole too fast": Case(("--pole", "-5000", "--out", "GEN"),
                                ("--pole = -5000.0", "too fast", ">= -200")),
    "gen --pole too slow": Case(("--pole", "-0.5", "--out", "GEN"),
                                ("--pole = -0.5", "must be <= -1")),
    "gen --ts too long": Case(("--ts", "1", "--out", "GEN"), ("--ts = 1.0", "<= 0.1")),
    "gen --ts too short": Case(("--ts", "1e-7", "--out", "GEN"), ("--ts = 1e-07", ">= 1e-05")),
    "gen --discretization": Case(("--discretization", "zoh", "--out", "GEN"),
                                 ("'--discretization'", "'zoh'", "'tustin', 'exact'")),
    "gen unknown option": Case(("--poles", "-50", "--out", "GEN"), ("--poles", "--pole")),
    "gen unknown command": Case(("simulate",), ("No such command 'simulate'",)),
    "gen --out missing": Case(("--pole", "-50"), ("--out", "required")),
    "gen unrepresentable": Case(("--ts", "1e-5", "--pole", "-1", "--out", "GEN"),
                                ("pole = -1 rad/s", "cannot be represented")),
    # ---- generate: robot.toml ----
    "cfg missing file": Case(("--config", "W/none.toml", "--out", "GEN"),
                             ("--config", "none.toml", "does not exist")),
    "cfg is a directory": Case(("--config", "W", "--out", "GEN"), ("--config", "is a directory")),
    "cfg not utf-8": Case(("--config", "W/in.toml", "--out", "GEN"), ("--config", "not UTF-8"),
                          files={"in.toml": b"\xff\xfe pole = -50\n"}),
    "cfg malformed": Case(("--config", "W/in.toml", "--out", "GEN"), ("malformed TOML",),
                          files=toml("ts = = 3\n" + AX)),
    "cfg unknown key": Case(("--config", "W/in.toml", "--out", "GEN"),
                            ("speed = 3", "unknown key"), files=toml("speed = 3\n" + AX)),
    "cfg pwm_top small": Case(("--config", "W/in.toml", "--out", "GEN"),
                              ("pwm_top = 10", "must be >= 15"), files=toml("pwm_top = 10\n" + AX)),
    "cfg pwm_top fraction": Case(("--config", "W/in.toml", "--out", "GEN"),
                                 ("pwm_top = 799.5", "integer"),
                                 files=toml("pwm_top = 799.5\n" + AX)),
    "cfg pwm_frequency": Case(("--config", "W/in.toml", "--out", "GEN"),
                              ("pwm_frequency_hz = 50", ">= 100"),
                              files=toml("pwm_frequency_hz = 50\n" + AX)),
    "cfg zero_command": Case(("--config", "W/in.toml", "--out", "GEN"),
                             ("zero_command = 'float'", "brake | coast"),
                             files=toml("zero_command = 'float'\n" + AX)),
    "cfg min_duty": Case(("--config", "W/in.toml", "--out", "GEN"),
                         ("min_duty = 0.9", "<= 0.5"), files=toml("min_duty = 0.9\n" + AX)),
    "cfg feedforward": Case(("--config", "W/in.toml", "--out", "GEN"),
                            ("feedforward = 'yes'", "true or false"),
                            files=toml("feedforward = 'yes'\n" + AX)),
    "cfg trajectory_order": Case(("--config", "W/in.toml", "--out", "GEN"),
                                 ("trajectory_order = 7", "10 | 5"),
                                 files=toml("trajectory_order = 7\n" + AX)),
    "cfg trajectory_order fraction": Case(("--config", "W/in.toml", "--out", "GEN"),
                                          ("trajectory_order = 10.5", "integer"),
                                          files=toml("trajectory_order = 10.5\n" + AX)),
    "cfg queue_length": Case(("--config", "W/in.toml", "--out", "GEN"),
                             ("queue_length = 65", "<= 64"),
                             files=toml("queue_length = 65\n" + AX)),
    "cfg no axes": Case(("--config", "W/in.toml", "--out", "GEN"),
                        ("axes = None", "at least one [axes.<name>]"), files=toml("ts = 0.001\n")),
    "cfg nine axes": Case(("--config", "W/in.toml", "--out", "GEN"), ("axes = 9", "at most 8"),
                          files=toml("".join(f"[axes.a{i}]\nA = 1\nB = 1\ncounts_per_rev = 100\n"
                                             for i in range(9)))),
    "cfg axis name": Case(("--config", "W/in.toml", "--out", "GEN"),
                          ("axes.Left = 'Left'", "[a-z][a-z0-9_]"),
                          files=toml("[axes.Left]\nA = 1\nB = 1\ncounts_per_rev = 100\n")),
    "cfg A zero": Case(("--config", "W/in.toml", "--out", "GEN"), ("axes.left.A = 0", "> 0"),
                       files=toml("[axes.left]\nA = 0\nB = 1\ncounts_per_rev = 1200\n")),
    "cfg B negative": Case(("--config", "W/in.toml", "--out", "GEN"),
                           ("axes.left.B = -1", ">= 0"),
                           files=toml("[axes.left]\nA = 1\nB = -1\ncounts_per_rev = 1200\n")),
    "cfg counts_per_rev missing": Case(("--config", "W/in.toml", "--out", "GEN"),
                                       ("axes.left.counts_per_rev = None", "required"),
                                       files=toml("[axes.left]\nA = 1\nB = 1\n")),
    "cfg max_speed": Case(("--config", "W/in.toml", "--out", "GEN"),
                          ("axes.left.max_speed_rad_s", "too fast", "limit 1000"),
                          files=toml(AX + "max_speed_rad_s = 1e6\n")),
    "cfg invert_motor": Case(("--config", "W/in.toml", "--out", "GEN"),
                             ("axes.left.invert_motor = 1", "true or false"),
                             files=toml(AX + "invert_motor = 1\n")),
    "cfg axis pole": Case(("--config", "W/in.toml", "--out", "GEN"),
                          ("axes.left.pole = 3", "must be < 0"), files=toml(AX + "pole = 3\n")),
    "cfg fault_stall_duty": Case(("--config", "W/in.toml", "--out", "GEN"),
                                 ("fault_stall_duty = 2", "<= 1"),
                                 files=toml("fault_stall_duty = 2\n" + AX)),
    "cfg fault time": Case(("--config", "W/in.toml", "--out", "GEN"),
                           ("fault_tracking_time_s = 100", "65535 ticks"),
                           files=toml("fault_tracking_time_s = 100\n" + AX)),
    "cfg axis fault_jump_counts": Case(("--config", "W/in.toml", "--out", "GEN"),
                                       ("axes.left.fault_jump_counts = -1", ">= 0"),
                                       files=toml(AX + "fault_jump_counts = -1\n")),
    "cfg experiment key": Case(("--config", "W/in.toml", "--out", "GEN"),
                               ("experiment.speed = 3", "unknown key"),
                               files=toml("[experiment]\nspeed = 3\n" + AX)),
    # ---- generate: the output directory ----
    "gen --out is a file": Case(("--out", "W/file"), ("--out", "not a directory"), rc=1,
                                files={"file": "mine"}),
    "gen --out under a file": Case(("--out", "W/file/fw"), ("--out", "is a file"), rc=1,
                                   files={"file": "mine"}),
    "gen hand-edited file": Case(("--pole", "-40", "--out", "GEN"),
                                 ("gpi_controller.c", "edited by hand", "--force"), rc=1),
    "gen foreign file": Case(("--pole", "-40", "--out", "GEN"),
                             ("Makefile", "not generated by climbgen"), rc=1),
    # ---- sim ----
    "sim unknown scenario": Case(("sim", "--scenario", "nope", "--out", "SIM"),
                                 ("--scenario = 'nope'", "built-in")),
    "sim scenario missing": Case(("sim", "--out", "SIM"), ("Missing option '--scenario'",)),
    "sim --encoder": Case(("sim", "--scenario", "case2", "--encoder", "pulses", "--out", "SIM"),
                          ("'--encoder'", "'pulses'", "'counter', 'isr'")),
    "sim bad --config": Case(("sim", "--config", "W/in.toml", "--scenario", "case2", "--out",
                              "SIM"), ("pole = 3", "must be < 0"), files=toml("pole = 3\n" + AX)),
    "sim scenario duration": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                                  ("duration_s = 0", "must be > 0"),
                                  files=toml("duration_s = 0\n" + STEP)),
    "sim move without duration": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                                      ("moves[0].duration_s = None", "required"),
                                      files=toml("duration_s = 1\n[[moves]]\ntarget_rad = 1\n")),
    "sim move axis": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                          ("moves.axis = 'middle'", "not an axis", "left, right"),
                          files=toml("duration_s = 1\n" + STEP + "axis = 'middle'\n")),
    "sim plant axis": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                           ("plant.axes.middle", "not an axis", "left, right"),
                           files=toml("duration_s = 1\n[plant.axes.middle]\nA = 100\n" + STEP)),
    "sim payload": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                        ("plant.payload_kg = -3", ">= 0"),
                        files=toml("duration_s = 1\n[plant]\npayload_kg = -3\n" + STEP)),
    "sim scenario name escapes --out": Case(
        ("sim", "--scenario", "W/in.toml", "--out", "SIM"),
        ("name = '../../escaped'", "plain file name"),
        files=toml("name = '../../escaped'\nduration_s = 1\n" + STEP)),
    "sim move too far": Case(
        ("sim", "--scenario", "W/in.toml", "--out", "SIM"),
        ("moves[1].target_rad = -4000.0", "1048576 counts"),
        files=toml("duration_s = 2\n[[moves]]\ntarget_rad = 4000\nduration_s = 0.5\n"
                   "[[moves]]\ntarget_rad = -4000\nduration_s = 0.5\n")),
    "sim move too long for ts": Case(
        ("--ts", "0.0001", "--pole", "-100", "sim", "--scenario", "W/in.toml", "--out", "SIM"),
        ("moves[0].duration_s = 10.0", "at most 65535 ticks"),
        files=toml("duration_s = 12\n[[moves]]\ntarget_rad = 1\nduration_s = 10\n")),
    "sim scenario twice": Case(("sim", "--scenario", "case2", "--scenario", "all", "--out",
                                "SIM"), ("--scenario = 'case2'", "given twice")),
    "sim fault kind": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                           ("faults[0].kind = 'melt'", "stall | encoder_lost"),
                           files=toml("duration_s = 1\n" + STEP + "[[faults]]\nkind = 'melt'\n"
                                      "axis = 'left'\nat_s = 0.1\n")),
    "sim fault axis": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                           ("faults.axis = 'middle'", "not an axis"),
                           files=toml("duration_s = 1\n" + STEP + "[[faults]]\nkind = 'stall'\n"
                                      "axis = 'middle'\nat_s = 0.1\n")),
    "sim fault after the end": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                                    ("faults[0].at_s = 5.0", "< duration_s = 1"),
                                    files=toml("duration_s = 1\n" + STEP + "[[faults]]\n"
                                               "kind = 'stall'\naxis = 'left'\nat_s = 5\n")),
    "sim --plant missing": Case(("sim", "--scenario", "case2", "--plant", "W/none.toml", "--out",
                                 "SIM"), ("--plant", "none.toml", "does not exist")),
    "sim --plant encoders differ": Case(
        ("sim", "--scenario", "case2", "--plant", "W/in.toml", "--out", "SIM"),
        ("--plant", "counts_per_rev", "differ"),
        files=toml("[axes.left]\nA = 159\nB = 11\ncounts_per_rev = 600\n[axes.right]\n"
                   "A = 260\nB = 13\ncounts_per_rev = 1200\n")),
    "sim foreign metrics.json": Case(("sim", "--scenario", "case2", "--out", "W/res"),
                                     ("metrics.json", "not a climbgen metrics file"), rc=1,
                                     files={"res/metrics.json": "my notes, not JSON\n"}),
    "sim --out is a file": Case(("sim", "--scenario", "case2", "--out", "W/file"),
                                ("--out", "not a directory"), rc=1, files={"file": "mine"}),
    # ---- identify ----
    "id missing log": Case(("identify", "W/none.csv", "--out", "ID/robot.toml"),
                           ("none.csv", "does not exist")),
    "id no log": Case(("identify",), ("Missing argument 'LOG...'",)),
    "id --kp": Case(("identify", "W/log.csv", "--kp", "0", "--out", "ID/robot.toml"),
                    ("--kp = 0.0", "must be > 0"), files={"log.csv": LOG_OK_HEADER}),
    "id --counts-per-rev": Case(("identify", "W/log.csv", "--counts-per-rev", "8"),
                                ("--counts-per-rev = 8", "16..1048576"),
                                files={"log.csv": LOG_OK_HEADER}),
    "id --axis": Case(("identify", "W/log.csv", "--axis", "Left", "--out", "ID/robot.toml"),
                      ("--axis = 'Left'", "[a-z][a-z0-9_]"), files={"log.csv": LOG_OK_HEADER}),
    "id --plot suffix": Case(("identify", "W/log.csv", "--plot", "ID/fit.gif"),
                             ("--plot", "fit.gif", ".png, .pdf, .svg"),
                             files={"log.csv": LOG_OK_HEADER}),
    "id --static-friction": Case(("identify", "W/log.csv", "--static-friction", "0.9"),
                                 ("--static-friction = 0.9", "0..0.5"),
                                 files={"log.csv": LOG_OK_HEADER}),
    "id --kind": Case(("identify", "W/log.csv", "--kind", "sine"), ("'--kind'", "'sine'"),
                      files={"log.csv": LOG_OK_HEADER}),
    "id log header": Case(("identify", "W/log.csv", "--out", "ID/robot.toml", "--plot",
                           "ID/fit.png"), ("log.csv", "missing column(s) u"),
                          files={"log.csv": "t,ref,pos\n0,0,0\n"}),
    "id log not utf-8": Case(("identify", "W/log.csv"), ("log.csv", "not UTF-8"),
                             files={"log.csv": b"\xff\xfe\x00\x01"}),
    "id log too short": Case(("identify", "W/log.csv", "--out", "ID/robot.toml"),
                             ("log.csv", "only 2 samples", "minimum 500"),
                             files={"log.csv": "t,ref,pos,u\n0,0,0,0\n0.001,0,0,0\n"}),
    "id invalid existing --out": Case(("identify", "W/log.csv", "--out", "W/bad.toml"),
                                      ("pole = 3", "must be < 0"),
                                      files={"log.csv": LOG_OK_HEADER,
                                             "bad.toml": "pole = 3\n" + AX}),
}


BOM = b"\xef\xbb\xbf"
NOT_UTF8 = b"\xff\xfe\x00 = 1\n"
LOG_CSV = "t,ref,pos,u\n0,0,0,0\n"
SCEN = "duration_s = 1\n" + STEP
#: A path nobody can create a file in, root included (sysfs refuses new files).
UNWRITABLE = "/sys/climbgen-test"
# ---- the cases ----
CASES.update({
    "id --out unwritable": Case(("identify", "W/log.csv", "--out", UNWRITABLE + "/robot.toml"),
                                ("--out", "robot.toml", "not writable"), rc=1,
                                files={"log.csv": LOG_OK_HEADER}),
    "id --out under a file": Case(("identify", "W/log.csv", "--out", "W/file/robot.toml"),
                                  ("--out", "file/robot.toml", "not a directory"), rc=1,
                                  files={"log.csv": LOG_OK_HEADER, "file": "mine"}),
    "id --out not a robot.toml": Case(("identify", "W/log.csv", "--out", "W/notes.csv"),
                                      ("--out = ", "notes.csv", "not a robot.toml"),
                                      files={"log.csv": LOG_OK_HEADER, "notes.csv": LOG_CSV}),
    "id --out not utf-8": Case(("identify", "W/log.csv", "--out", "W/bin.toml"),
                               ("--out = ", "bin.toml", "not UTF-8"),
                               files={"log.csv": LOG_OK_HEADER, "bin.toml": NOT_UTF8}),
    "id --out is a directory": Case(("identify", "W/log.csv", "--out", "ID"),
                                    ("--out", "is a directory"),
                                    files={"log.csv": LOG_OK_HEADER}),
    "id --plot unwritable": Case(("identify", "W/log.csv", "--out", "ID/robot.toml", "--plot",
                                  UNWRITABLE + "/fit.png"), ("--plot", "fit.png", "not writable"),
                                 rc=1, files={"log.csv": LOG_OK_HEADER}),
    "id --plot is a directory": Case(("identify", "W/log.csv", "--plot", "W/d.png"),
                                     ("--plot", "d.png", "is a directory"),
                                     files={"log.csv": LOG_OK_HEADER, "d.png/x": "mine"}),
    "id --plot is --out": Case(("identify", "W/log.csv", "--out", "W/a.png", "--plot",
                                "W/a.png"), ("--plot", "a.png", "is the --out file too"),
                               files={"log.csv": LOG_OK_HEADER}),
    "gen --measure without toolchains": Case(
        ("--measure", "--out", "GEN"), ("--measure = 'all'", "missing", "--measure=auto"),
        env={"PATH": "/nonexistent"}),
    "gen --measure bad mode": Case(("--measure=some", "--out", "GEN"),
                                   ("'--measure'", "'some'", "'all', 'auto'")),
    "sim scenario shorter than its moves": Case(
        ("sim", "--scenario", "W/in.toml", "--out", "SIM"),
        ("duration_s = 0.5", "shorter than its moves", "ends at 0.8 s"),
        files=toml("duration_s = 0.5\n[[moves]]\ntarget_rad = 1\nduration_s = 0.8\n")),
    "sim scenario shorter than one axis' moves": Case(
        ("sim", "--scenario", "W/in.toml", "--out", "SIM"),
        ("duration_s = 1.2", "moves[1] of axis left ends at 1.3 s"),
        files=toml("duration_s = 1.2\n" + STEP + "dwell_s = 0.3\n[[moves]]\naxis = 'left'\n"
                   "target_rad = 0\nduration_s = 0.5\n")),
    "sim --config before and after": Case(
        ("--config", "W/in.toml", "sim", "--config", "W/in.toml", "--scenario", "case2", "--out",
         "SIM"), ("--config", "in.toml", "before `sim`", "give it once"), files=toml(ROBOT_TOML)),
    "cfg BOM and a bad key": Case(("--config", "W/in.toml", "--out", "GEN"),
                                  ("speed = 3", "unknown key"),
                                  files={"in.toml": BOM + b"speed = 3\n" + AX.encode()}),
    "sim scenario BOM and a bad key": Case(("sim", "--scenario", "W/in.toml", "--out", "SIM"),
                                           ("speed = 3", "unknown key"),
                                           files={"in.toml": BOM + b"speed = 3\n"
                                                  + SCEN.encode()}),
    # ---- output paths of every command ----
    "gen --out unwritable": Case(("--out", UNWRITABLE + "/fw"), ("--out", "not writable"), rc=1),
    "sim --out unwritable": Case(("sim", "--scenario", "case2", "--out", UNWRITABLE + "/res"),
                                 ("--out", "not writable"), rc=1),
    "gen --out dangling symlink": Case(("--out", "W/link"), ("--out", "link", "does not exist"),
                                       rc=1, links={"link": "gone"}),
    "sim --out dangling symlink": Case(("sim", "--scenario", "case2", "--out", "W/link"),
                                       ("--out", "link", "does not exist"), rc=1,
                                       links={"link": "gone"}),
    "gen --out symlink to a file": Case(("--out", "W/link"), ("--out", "not a directory"), rc=1,
                                        files={"file": "mine"}, links={"link": "file"}),
    "gen file where a directory goes": Case(("--out", "W/fw"),
                                            ("--out", "ports is a file", "directory"), rc=1,
                                            files={"fw/ports": "mine"}),
    "gen directory where a file goes": Case(("--out", "W/fw"),
                                            ("--out", "Makefile is a directory"), rc=1,
                                            files={"fw/Makefile/notes": "mine"}),
    "gen stale hand-edited file": Case(("--pole", "-40", "--out", "GEN"),
                                       ("old.c", "stale generated file", "--force"), rc=1),
})

CASES.update({
    "tune --out unwritable": Case(("tune", "--scenario", "case2", "--out", UNWRITABLE + "/t"),
                                  ("--out", "not writable"), rc=1),
    "tune --out is a file": Case(("tune", "--scenario", "case2", "--out", "W/file"),
                                 ("--out", "not a directory"), rc=1, files={"file": "mine"}),
    "tune --config before and after": Case(
        ("--config", "W/in.toml", "tune", "--config", "W/in.toml", "--scenario", "case2",
         "--out", "W/t"), ("--config", "before `tune`", "give it once"), files=toml(ROBOT_TOML)),
    "tune --max-u": Case(("tune", "--scenario", "case2", "--max-u", "2", "--out", "W/t"),
                         ("--max-u = 2.0", "<= 1")),
    "tune scenario shorter than its moves": Case(
        ("tune", "--scenario", "W/in.toml", "--out", "W/t"),
        ("duration_s = 0.5", "ends at 0.8 s"),
        files=toml("duration_s = 0.5\n[[moves]]\ntarget_rad = 1\nduration_s = 0.8\n")),
})

CASES.update({
    "robust --out unwritable": Case(("robust", "--scenario", "case2", "--samples", "2", "--out",
                                     UNWRITABLE + "/r"), ("--out", "not writable"), rc=1),
    "robust --out is a file": Case(("robust", "--scenario", "case2", "--samples", "2", "--out",
                                    "W/file"), ("--out", "not a directory"), rc=1,
                                   files={"file": "mine"}),
    "robust --config before and after": Case(
        ("--config", "W/in.toml", "robust", "--config", "W/in.toml", "--scenario", "case2",
         "--samples", "2", "--out", "W/r"), ("--config", "before `robust`", "give it once"),
        files=toml(ROBOT_TOML)),
    "robust --config missing": Case(("robust", "--config", "W/dir with spaces/é.toml",
                                     "--scenario", "case2", "--samples", "2", "--out", "W/r"),
                                    ("--config", "é.toml", "does not exist")),
})

#: Input-file options of every command: (case prefix, argv with FILE for the path, field named).
FILE_OPTIONS = (
    ("gen --config", ("--config", "FILE", "--out", "GEN"), "--config"),
    ("sim --config", ("sim", "--config", "FILE", "--scenario", "case2", "--out", "SIM"),
     "--config"),
    ("sim --plant", ("sim", "--plant", "FILE", "--scenario", "case2", "--out", "SIM"), "--plant"),
    ("sim --scenario", ("sim", "--scenario", "FILE", "--out", "SIM"), "--scenario"),
    ("id LOG", ("identify", "FILE", "--out", "ID/robot.toml"), ""),
    ("id --friction-log", ("identify", "W/log.csv", "--friction-log", "FILE", "--out",
                           "ID/robot.toml"), ""),
    ("tune --config", ("tune", "--config", "FILE", "--scenario", "case2", "--out", "W/t"),
     "--config"),
    ("tune --scenario", ("tune", "--scenario", "FILE", "--out", "W/t"), "--scenario"),
)
#: Bad files: (name, path under W, files to create, needles besides the path)
BAD_FILES = (
    ("missing, spaces and accents", "dir with spaces/éà.txt", {}, ("file",)),
    ("a directory", "dir.txt", {"dir.txt/x": "mine"}, ("directory",)),
    ("not UTF-8", "bin.txt", {"bin.txt": NOT_UTF8}, ("UTF-8",)),
)
for _prefix, _argv, _field in FILE_OPTIONS:
    for _what, _path, _files, _needles in BAD_FILES:
        _files = {**_files, "log.csv": LOG_OK_HEADER}
        CASES[f"{_prefix} {_what}"] = Case(
            tuple("W/" + _path if a == "FILE" else a for a in _argv),
            (_field, Path(_path).name, *_needles) if _field else (Path(_path).name, *_needles),
            files=_files)

#: Every robot.toml key, with a value of the wrong type and one far out of range, through
#: generation, the co-simulation's --plant and identify's existing --out.
for _table, _keys in (("", config.TOP_KEYS), ("axes.left.", config.AXIS_KEYS),
                      ("experiment.", config.EXPERIMENT_KEYS)):
    for _key in _keys:
        for _value, _shown in (("'x'", "'x'"), ("1e300", "")):
            if _table == "axes.left.":
                _ax = "".join(line + "\n" for line in AX.splitlines()
                              if not line.startswith(_key + " "))
                _text = _ax + f"{_key} = {_value}\n"
            elif _table == "experiment.":
                _text = f"[experiment]\n{_key} = {_value}\n" + AX
            else:
                _text = f"{_key} = {_value}\n" + AX
            _field = f"{_table}{_key} = {_shown}"
            CASES[f"cfg {_table}{_key} = {_value}"] = Case(
                ("--config", "W/in.toml", "--out", "GEN"), (_field,), files=toml(_text))
for _key in ("pole", "A", "kp"):
    _table = {"pole": "", "A": "axes.left.", "kp": "experiment."}[_key]
    _text = (f"{_key} = 'x'\n" + AX if not _table else
             AX.replace("A = 159\n", "A = 'x'\n") if _key == "A" else
             f"[experiment]\n{_key} = 'x'\n" + AX)
    CASES[f"sim --plant {_table}{_key}"] = Case(
        ("sim", "--plant", "W/in.toml", "--scenario", "case2", "--out", "SIM"),
        (f"{_table}{_key} = 'x'",), files=toml(_text))
    CASES[f"id existing --out {_table}{_key}"] = Case(
        ("identify", "W/log.csv", "--out", "W/in.toml"), (f"{_table}{_key} = 'x'",),
        files={"log.csv": LOG_OK_HEADER, **toml(_text)})


def _snapshot(root: Path) -> dict[str, tuple[int, bytes]]:
    """Every path under ``root``: (mode, content; a directory's "<dir>", a link's target)."""
    def entry(p: Path) -> tuple[int, bytes]:
        st = p.lstat()
        if p.is_symlink():
            return st.st_mode, b"<link> " + os.readlink(p).encode()
        return st.st_mode, (b"<dir>" if p.is_dir() else p.read_bytes())
    return {p.relative_to(root).as_posix(): entry(p) for p in sorted(root.rglob("*"))}


def _prepare(case_dir: Path, base: Path, name: str, case: Case) -> list[str]:
    shutil.copytree(base, case_dir)
    work = case_dir / "w"
    work.mkdir()
    for rel, content in case.files.items():
        p = work / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
    for rel, target in case.links.items():
        (work / rel).symlink_to(target)
    gen = case_dir / "gen"
    if name == "gen stale hand-edited file":
        c = gen / "ports" / "old.c"
        c.write_text((gen / "gpi_controller.c").read_text() + "/* my tweak */\n")
    if name == "gen hand-edited file":
        c = gen / "gpi_controller.c"
        c.write_text(c.read_text() + "/* my tweak */\n")
    if name == "gen foreign file":
        (gen / "Makefile").write_text("all:\n\techo mine\n")
    subst = {"GEN": str(gen), "SIM": str(case_dir / "res" / "sim"), "ID": str(case_dir / "id"),
             "W": str(work)}
    out = []
    for a in case.argv:
        for key, value in subst.items():
            if a == key or a.startswith(key + "/"):
                a = value + a[len(key):]
                break
        out.append(a)
    return out


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """What every case starts from: existing outputs of all three subcommands."""
    root = tmp_path_factory.mktemp("bad-base") / "base"
    fwbuild.generate(root / "gen")
    sim = root / "res" / "sim"
    sim.mkdir(parents=True)
    (sim / "metrics.json").write_text('{"scenarios": {"case2": {"axes": {}}}}\n')
    (sim / "case2.png").write_bytes(b"\x89PNG previous run")
    (sim / "case2.csv").write_text("t_s,left\n0,0\n")
    ident = root / "id"
    ident.mkdir()
    (ident / "robot.toml").write_text(ROBOT_TOML)
    (ident / "fit.png").write_bytes(b"\x89PNG previous fit")
    return root


def _warm() -> None:
    """Worker start: import what the subcommands import, once."""
    import climbgen.cli  # noqa: F401
    import climbgen.codegen.identify.fit  # noqa: F401
    import climbgen.sim.cosim  # noqa: F401
    import climbgen.sim.report  # noqa: F401


def _call(job: tuple[str, list[str]]) -> tuple[int, str, str]:
    """climbgen.cli.main(argv) in case_dir: (exit status, stdout, stderr)."""
    from climbgen.cli import main

    case_dir, argv, env = job
    os.chdir(case_dir)
    saved = dict(os.environ)
    os.environ.update(env)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # noqa: BLE001 - what the interpreter would print
            traceback.print_exc()
            rc = 1
        finally:
            os.environ.clear()
            os.environ.update(saved)
    return rc, out.getvalue(), err.getvalue()


#: run as real subprocesses as well (one per subcommand): same status and output
SUBPROCESS_CHECKED = ("cfg pwm_top small", "sim move too far", "id --kp")


@pytest.fixture(scope="module")
def results(base: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    runs = tmp_path_factory.mktemp("bad-runs")
    jobs, befores = [], {}
    for idx, (name, case) in enumerate(CASES.items()):
        case_dir = runs / f"case{idx:02d}"
        argv = _prepare(case_dir, base, name, case)
        befores[name] = _snapshot(case_dir)
        jobs.append((str(case_dir), argv, case.env))
    cwd = os.getcwd()
    try:
        with multiprocessing.get_context("fork").Pool(2, initializer=_warm) as pool:
            outcomes = pool.map(_call, jobs, chunksize=1)
    finally:
        os.chdir(cwd)
    return {name: (outcome, befores[name], _snapshot(Path(case_dir)), case_dir, argv)
            for (name, _), (case_dir, argv, _), outcome in zip(CASES.items(), jobs, outcomes)}


def test_matrix_is_broad() -> None:
    kinds = {"gen": 0, "cfg": 0, "sim": 0, "id": 0, "tune": 0, "robust": 0}
    for name in CASES:
        kinds[name.split()[0]] += 1
    assert sum(kinds.values()) >= 150 and min(kinds.values()) >= 4, kinds


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input(name: str, results: dict[str, tuple]) -> None:
    case = CASES[name]
    (rc, stdout, stderr), before, after, _, _ = results[name]
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1 and lines[0].startswith("climbgen: error: "), stderr
    for needle in case.needles:
        assert needle in lines[0], (needle, lines[0])
    assert rc == case.rc, (rc, lines[0])
    assert stdout == "", stdout
    changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
    assert not changed, f"files added, removed or changed: {changed}"


@pytest.mark.parametrize("name", SUBPROCESS_CHECKED)
def test_real_process_agrees(name: str, results: dict[str, tuple]) -> None:
    """The console-script path (a new interpreter) prints and exits exactly as main() did."""
    outcome, before, _, case_dir, argv = results[name]
    proc = subprocess.run([sys.executable, "-m", "climbgen", *argv], capture_output=True,
                          text=True, env=ENV, cwd=case_dir, timeout=300)
    assert (proc.returncode, proc.stdout, proc.stderr) == outcome
    assert _snapshot(Path(case_dir)) == before


def test_integral_float_order_is_the_integer(tmp_path: Path) -> None:
    """trajectory_order = 10.0 means 10 (it used to reach trajectory.h as `10.0`)."""
    cfg = tmp_path / "robot.toml"
    cfg.write_text("trajectory_order = 10.0\n" + AX)
    r = subprocess.run([sys.executable, "-m", "climbgen", "--config", str(cfg), "--out",
                        str(tmp_path / "fw")], capture_output=True, text=True, env=ENV,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "#define TRAJ_ORDER 10\n" in (tmp_path / "fw" / "trajectory.h").read_text()
