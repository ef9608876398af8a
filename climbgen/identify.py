"""``climbgen identify``: the click command over climbgen.codegen.identify; the only part of
identification touching files (application layer).

Order of work: read and validate every log and option, analyse the ramp, fit the step logs,
build every output in memory (the robot.toml text is validated with
``climbgen.codegen.config.loads``), then write them with ``climbgen.codegen.output.write_files``
(staged beside their targets, then one rename each).  A failure at any point leaves existing files
untouched.
"""

from __future__ import annotations

import codecs
import json
import math
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import click

from climbgen.codegen import config, output
from climbgen.codegen.config import ConfigError
from climbgen.codegen.identify.errors import IdentifyError
from climbgen.codegen.output import OutputError
from climbgen.codegen.progress import Progress

if TYPE_CHECKING:  # the numerical modules load scipy: imported when the command runs
    import numpy as np

    from climbgen.codegen.identify import friction, logs

DEFAULT_KP = 0.005
PLOT_FORMATS = ("png", "pdf", "svg")


def _unreadable(path: Path, exc: OSError | UnicodeDecodeError) -> IdentifyError:
    """The one-line error for a file that cannot be read as UTF-8 text."""
    if isinstance(exc, FileNotFoundError):
        return IdentifyError(str(path), "file does not exist")
    if isinstance(exc, IsADirectoryError):
        return IdentifyError(str(path), "is a directory, not a log")
    if isinstance(exc, UnicodeDecodeError):
        return IdentifyError(str(path), "is not UTF-8 text", "write the log as plain CSV text")
    return IdentifyError(str(path), f"cannot be read ({exc.strerror})")


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _unreadable(path, exc) from None


def _readable(path: Path) -> None:
    """IdentifyError unless ``path`` can be opened and starts as UTF-8 text (checked for every
    log before any is analysed: a bad last file fails at once, not after a long fit)."""
    try:
        with open(path, "rb") as fh:
            codecs.getincrementaldecoder("utf-8")().decode(fh.read(1 << 16))
    except (OSError, UnicodeDecodeError) as exc:
        raise _unreadable(path, exc) from None


def _bar(quiet: bool) -> Progress:
    """Progress of a long log (reading, fitting) on a terminal's stderr; else silent."""
    return Progress(None, "climbgen identify", quiet=quiet)


def _check_existing_out(out: Path) -> bool:
    """True if --out exists; it must then be a valid robot.toml (never overwritten if not)."""
    output.check_dir(out.parent if str(out.parent) else Path("."), "--out", out)
    if out.is_dir():
        raise OutputError(f"--out {out}: is a directory, not a robot.toml file")
    if not out.exists():
        return False
    try:
        config.load(out, option="--out")
    except ConfigError as exc:
        if exc.field == "--out":  # not TOML at all: say what --out must be
            raise ConfigError("--out", str(out), f"not a robot.toml ({exc.limit}); "
                              "choose a new file or a valid robot.toml to update") from None
        raise
    return True


def _validated_toml(out: Path, axis: str, values: dict[str, float | int], note: str) -> str:
    """The new robot.toml text, proven loadable by climbgen.codegen.config.loads."""
    from climbgen.codegen.identify import report

    existing = _read(out) if _check_existing_out(out) else None
    text = report.toml_with_axis(existing, axis, values, note)
    try:
        report.check_toml(text, axis, values)
        config.loads(text, str(out), "--out")
    except ConfigError as exc:  # name the option and the key
        raise IdentifyError(f"--out {out}", f"the updated file would not load "
                            f"({exc.field} = {exc.value!r}: {exc.limit})",
                            "fix that key or write to a new file") from None
    except ValueError as exc:
        raise IdentifyError(f"--out {out}", f"cannot update [axes.{axis}] in place "
                            f"({exc})", "write to a new file and merge by hand") from None
    return text


def _check_options(kp: float, counts_per_rev: int, static: float | None, axis: str,
                   plot_path: Path | None, friction_log: Path | None) -> str | None:
    from climbgen.codegen.identify import friction

    if not (math.isfinite(kp) and 0.0 < kp <= 1.0):
        raise ConfigError("--kp", kp, "must be > 0 and <= 1 PWM per count")
    if not 16 <= counts_per_rev <= 1 << 20:
        raise ConfigError("--counts-per-rev", counts_per_rev, "must be 16..1048576")
    if static is not None:
        if not (math.isfinite(static) and 0.0 <= static <= friction.MAX_FRICTION):
            raise ConfigError("--static-friction", static,
                              f"must be 0..{friction.MAX_FRICTION:g} PWM")
        if friction_log is not None:
            raise ConfigError("--static-friction", static,
                              "give either --friction-log or --static-friction, not both")
    if not config.AXIS_NAME_RE.match(axis):
        raise ConfigError("--axis", axis, f"axis names must match {config.AXIS_NAME_PATTERN}")
    if plot_path is None:
        return None
    fmt = plot_path.suffix.lower().lstrip(".")
    if fmt not in PLOT_FORMATS:
        raise ConfigError("--plot", str(plot_path),
                          f"must end in {', '.join('.' + f for f in PLOT_FORMATS)}")
    if plot_path.is_dir():
        raise OutputError(f"--plot {plot_path}: is a directory")
    output.check_dir(plot_path.parent if str(plot_path.parent) else Path("."), "--plot",
                     plot_path)
    return fmt


@click.command("identify", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("log_paths", metavar="LOG...", nargs=-1, required=True,
                type=click.Path(path_type=Path, dir_okay=False))
@click.option("--kind", type=click.Choice(["auto", "ramp", "step"]), default="auto",
              show_default=True, help="Experiment of the LOG files: open-loop PWM ramp (static "
              "friction) or closed-loop P steps (A, B); auto tells them apart.")
@click.option("--friction-log", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Ramp log giving the static friction for the step fit.")
@click.option("--static-friction", type=float, default=None,
              help="Known static friction, PWM fraction (both directions).")
@click.option("--kinetic", type=click.Choice(["fit", "static"]), default="fit",
              show_default=True, help="With a known static friction: fit the friction of the "
              "moving wheel, or use the static value in motion too (the paper's model).")
@click.option("--kp", type=float, default=DEFAULT_KP, show_default=True,
              help="P gain of the step experiment, PWM per encoder count.")
@click.option("--counts-per-rev", type=int, default=config.DEFAULT_COUNTS_PER_REV,
              show_default=True, help="Encoder counts per wheel revolution.")
@click.option("--axis", default="left", show_default=True,
              help="Axis name for the [axes.<name>] table of --out.")
@click.option("--out", "out", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="robot.toml to write, or to update in place ([axes.<name>]: A, B, "
                   "counts_per_rev and min_duty = the static friction; every other line, "
                   "comment included, kept).")
@click.option("--plot", "plot_path", type=click.Path(path_type=Path, dir_okay=False),
              default=None, help="Save measured vs fitted response (.png, .pdf or .svg).")
@click.option("--json", "as_json", is_flag=True,
              help="Print the estimates as one JSON object instead of the table.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors and warnings.")
@click.option("-v", "--verbose", count=True, help="Print more (repeatable): the files written.")
@click.pass_context
def identify(ctx: click.Context, log_paths: tuple[Path, ...], kind: str,
             friction_log: Path | None, static_friction: float | None, kinetic: str, kp: float,
             counts_per_rev: int, axis: str, out: Path | None, plot_path: Path | None,
             as_json: bool = False, quiet: bool = False, verbose: int = 0) -> None:
    """Identify A, B and the static friction of one wheel from experiment logs.

    LOG files are CSV with the header t,ref,pos,u (s, rad, rad, PWM fraction in [-1, 1]), one
    row per controller sample.  A ramp log (open-loop PWM ramp in both directions) gives the
    static friction; step logs (reference steps under u = kp*(ref - pos) in counts) give A and
    B of G(s) = A/(s(s+B)), fitted by simulating the same closed loop.  Any log with at least
    two steps (one up, one down) is fitted; the fit is refused only when the model does not
    reproduce the log or a parameter is not determined (its 95 % interval is +-50 % or wider,
    +-0.05 PWM for a fitted friction); wider than +-5 % (0.01 PWM) warns.  Experiments, log
    format and accuracy: docs/identify.md (installed with climbgen as climbgen/docs/identify.md).
    """
    import numpy as np

    # Absurd logs (1e308 positions, ...) must end in one line, not in numpy's warnings.
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        root = ctx.find_root().obj or {}      # -q/--json given before `identify`
        _identify(log_paths, kind, friction_log, static_friction, kinetic, kp, counts_per_rev,
                  axis, out, plot_path, as_json or root.get("json", False),
                  quiet or root.get("quiet", False))


def _identify(log_paths: tuple[Path, ...], kind: str, friction_log: Path | None,
              static_friction: float | None, kinetic: str, kp: float, counts_per_rev: int,
              axis: str, out: Path | None, plot_path: Path | None,
              as_json: bool = False, quiet: bool = False) -> None:
    """The body of :func:`identify` (see there)."""
    from climbgen.codegen.identify import fit as fitmod
    from climbgen.codegen.identify import friction, logs, report

    fmt = _check_options(kp, counts_per_rev, static_friction, axis, plot_path, friction_log)
    if out is not None and plot_path is not None and out.absolute() == plot_path.absolute():
        raise ConfigError("--plot", str(plot_path), "is the --out file too; give two files")
    if out is not None:  # fail before the fit if the file cannot take the result
        _validated_toml(out, axis, {"A": 1.0, "B": 1.0, "counts_per_rev": counts_per_rev,
                                    "min_duty": 0.0}, "# climbgen identify: dry run")
    ramps: list[tuple[logs.Log, np.ndarray]] = []
    steps: list[fitmod.StepData] = []
    per_rad = counts_per_rev / (2.0 * math.pi)
    inputs = [(p, kind) for p in log_paths]
    if friction_log is not None:
        inputs.append((friction_log, "ramp"))
    for path, _ in inputs:       # every file readable before any analysis
        _readable(path)
    bar = _bar(quiet or as_json)
    for path, k in inputs:
        log = logs.read(path, progress=bar.note)
        pos_c = logs.counts(log, counts_per_rev)
        k = logs.detect_kind(log, counts_per_rev) if k == "auto" else k
        if k == "ramp":
            ramps.append((log, pos_c))
        else:
            logs.check_step(log, pos_c, kp, counts_per_rev)
            steps.append(fitmod.StepData(log=log, ref_c=log.ref * per_rad, pos_c=pos_c))
    if len(ramps) > 1:
        raise IdentifyError(", ".join(r[0].source for r in ramps), "more than one ramp log",
                            "give one ramp log (it holds both directions)")
    if ramps and static_friction is not None:
        raise ConfigError("--static-friction", static_friction,
                          f"{ramps[0][0].source} is a ramp log already; give one or the other")
    ramp: friction.RampResult | None = None
    ramp_log: logs.Log | None = None
    ramp_counts: np.ndarray | None = None
    if ramps:
        ramp_log, ramp_counts = ramps[0]
        ramp = friction.static_friction(ramp_log, ramp_counts, counts_per_rev)
    if not steps and out is not None:
        raise IdentifyError(str(out), "--out needs a step log to fit A and B",
                            "record the closed-loop step experiment and pass its log")
    result = None
    if steps:
        known = ((ramp.f_pos, ramp.f_neg) if ramp is not None else
                 (static_friction, static_friction) if static_friction is not None else None)
        result = fitmod.fit(steps, kp, counts_per_rev, known,
                            "ramp" if ramp is not None else "given", kinetic=kinetic,
                            progress=bar.note)
    bar.close()
    toml_text = None
    if out is not None and result is not None:
        values: dict[str, float | int] = {"A": result.plant.A, "B": result.plant.B,
                                          "counts_per_rev": counts_per_rev,
                                          "min_duty": report.min_duty(result, ramp,
                                                                      static_friction)}
        note = report.comment(result, ramp, static_friction, [d.log.source for d in steps])
        toml_text = _validated_toml(out, axis, values, note)
    image = None
    if plot_path is not None and fmt is not None:
        image = report.plot(result, steps, ramp, ramp_log, ramp_counts, counts_per_rev, fmt)
    outputs: dict[Path, bytes | str] = {}
    options: dict[Path, str] = {}
    if toml_text is not None and out is not None:
        outputs[out], options[out] = toml_text, "--out"
    if image is not None and plot_path is not None:
        outputs[plot_path], options[plot_path] = image, "--plot"
    if outputs:
        output.write_files(outputs, options)
    if as_json:
        click.echo(json.dumps(report.as_json(result, ramp, axis=axis, kp=kp,
                                             counts_per_rev=counts_per_rev,
                                             written=[str(p) for p, _ in outputs]),
                              sort_keys=True))
        return
    if not quiet:
        click.echo(report.table(result, ramp, axis=axis, kp=kp, counts_per_rev=counts_per_rev,
                                n_logs=len(steps), static_given=static_friction))
    for line in result.warnings if result is not None else []:
        click.echo(f"climbgen: warning: {line}", err=True)
    if quiet:
        return
    if toml_text is not None:
        click.echo(f"wrote {out} ([axes.{axis}])")
    if image is not None:
        click.echo(f"wrote {plot_path}")
