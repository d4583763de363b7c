"""``iacli calibrate``: tighten the uncertainty box from free-motion logs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import (
    CalibrationForm,
    ConfigArg,
    MethodChoice,
    NoiseMode,
    OutlierMode,
    OutputFormat,
    QuietOpt,
    SchedulerOpt,
    VerboseOpt,
    choices,
    set_verbosity,
)

app = typer.Typer()


def parse_margin(text: str) -> float:
    """``10%`` or ``0.1`` -> 0.1 (a bare number above 1 is refused as ambiguous)."""
    from iacli.errors import UsageError

    s = text.strip()
    try:
        if s.endswith("%"):
            v = float(s[:-1]) / 100.0
        else:
            v = float(s)
            if v > 1:
                raise UsageError(f"--margin: {text!r} is ambiguous: write {s}% or "
                                  f"{v / 100:g}")
    except ValueError:
        raise UsageError(f"--margin: expected a percentage like 10% or a fraction like "
                          f"0.1, got {text!r}") from None
    if not (v >= 0 and v < 1e6):
        raise UsageError(f"--margin: must be >= 0, got {text!r}")
    return v


def _echo(warnings: list[str]) -> list[str]:
    for w in warnings:
        typer.echo(f"iacli: warning: {w}", err=True)
    return warnings


def _check_paths(config: Path, urdf: Path, out: Path, report: Path | None, logs: list[Path],
                 held: list[Path]) -> Path:
    """Refuse outputs that would overwrite an input or land inside a log directory, and
    missing logs; returns the report directory."""
    from iacli.errors import LogError, UsageError
    from iacli.io.guard import refuse_overwrite

    refuse_overwrite("--out", out, (config, urdf, *logs, *held))
    for p in [*logs, *held]:
        if not p.exists():
            raise LogError(f"{p}: log not found")
    if out.exists() and out.is_dir():
        raise UsageError(f"{out}: --out must be a YAML file path, not a directory")
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise UsageError(f"{out}: --out must end in .yaml or .yml")
    rep_dir = report if report is not None else out.with_name(out.stem + "_report")
    refuse_overwrite("--report", rep_dir, (config, urdf, *logs, *held))
    if rep_dir.resolve() == out.resolve():
        raise UsageError(f"{rep_dir}: --report must differ from --out")
    for p in [*logs, *held]:
        rp = p.resolve()
        for what, target in (("--out", out), ("--report", rep_dir)):
            t = target.resolve()
            if t == rp or (rp.is_dir() and t.is_relative_to(rp)):
                raise UsageError(f"{target}: {what} would overwrite the log {p}")
    if not out.parent.exists():
        raise UsageError(f"{out}: directory {out.parent} does not exist")
    return rep_dir


def _make_report_dir(rep_dir: Path) -> list[Path]:
    """Create ``rep_dir``; returns the directories this created, innermost first."""
    from iacli.errors import UsageError

    made = [d for d in (rep_dir, *rep_dir.parents) if not d.exists()]
    try:
        rep_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{rep_dir}: cannot create the report directory "
                         f"({exc.strerror or exc})") from None
    return made


def _calibrate_and_compare(cfg: Any, logs: list[Path], held: list[Path], opts: Any,
                           out: Path, method: str, jobs: int, scheduler: str | None,
                           quiet: bool = False) -> tuple[Any, list[Any]]:
    """Calibrate, then replay the logs with both configs; the calibrated YAML appears
    under ``out`` only if both succeed (a bad --hold-out log leaves nothing)."""
    from iacli.calibration import calibrate as run_calibration
    from iacli.calibration.calibrate import outlier_messages
    from iacli.calibration.evaluate import compare
    from iacli.cli.progress import PhaseProgress
    from iacli.config import load_config
    from iacli.errors import ConfigError, InternalError
    from iacli.fleet.cluster import cluster_mapper
    from iacli.io.atomic import AtomicFile
    from iacli.reports.calibrate_report import calibrated_yaml
    from iacli.reports.detect_figures import ResidualBuffer

    prog = PhaseProgress(not quiet)
    f: AtomicFile | None = None
    try:
        with cluster_mapper(scheduler, "calibrate", prog) as mapper:   # per-log work, LPs
            res = run_calibration(cfg, logs, opts, mapper)
            spans = set(outlier_messages(res.outliers, opts.outliers))  # said after replay
            res.warnings = _echo([w for w in res.warnings if w not in spans])
            f = AtomicFile(out)
            f.fh.write(calibrated_yaml(res, out, logs))
            f.fh.flush()
            try:
                new_cfg = load_config(f.tmp)     # what the user gets, exactly as written
            except ConfigError as exc:
                raise InternalError(f"{out}: the calibrated config does not load: "
                                    + str(exc).replace(f.tmp, str(out))) from None
            comps = compare(cfg, new_cfg, [(p, "calibration") for p in logs]
                            + [(p, "hold-out") for p in held], method,
                            jobs if scheduler is None else 1, sink=ResidualBuffer,
                            mapper=mapper)
        f.commit()                           # after the cluster has shut down
    except BaseException:
        if f is not None:
            f.abort()
        raise
    finally:
        prog.close()
    return res, comps


@app.command()
@handle_errors
def calibrate(
    config: ConfigArg,
    logs: Annotated[list[Path], typer.Argument(
        help="Free-motion logs (no contact): .csv, ROS 1 .bag, ROS 2 bag, plain .mcap.",
        metavar="LOG...", show_default=False)],
    out: Annotated[Path, typer.Option(
        "--out", "-o", metavar="CALIBRATED.yaml",
        help="The calibrated config to write (the URDF path is made relative to it).",
        show_default=False)],
    margin: Annotated[str, typer.Option(
        help="Headroom: the envelope this much wider than the tightest one containing the "
        "logs (and level 2's fitted noise bound this much larger).")] = "10%",
    hold_out: Annotated[list[Path] | None, typer.Option(
        "--hold-out", metavar="LOG",
        help="Free-motion logs not used for calibration: replayed through the detector with "
        "the declared and the calibrated config (false alarms, width). Repeatable.")] = None,
    level: Annotated[int, typer.Option(
        min=1, max=2, help="1: coulomb_extra + disturbance (and --friction) only; 2: "
        "set-membership identification of every parameter given as an interval first.")] = 2,
    friction: Annotated[bool, typer.Option(
        "--friction", help="Level 1 also fits viscous and Coulomb friction intervals.")
    ] = False,
    noise: Annotated[str, typer.Option(
        metavar=choices(NoiseMode),
        help="The bound on what the model leaves unexplained: declared (the config's "
        "coulomb_extra + disturbance: the true parameters stay inside if it holds, level 1 "
        "stays inside it) or fit (level 2: the smallest bound the data allow x (1 + "
        "margin), level 1: unbounded; tighter, not guaranteed).")
    ] = NoiseMode.declared.value,
    form: Annotated[str, typer.Option(
        metavar=choices(CalibrationForm),
        help="Rows to identify on: momentum (acceleration-free, the detector's default "
        "form), per_sample (the paper's, with acceleration_error) or auto (the config's "
        "detection.form).")] = CalibrationForm.auto.value,
    outliers: Annotated[str, typer.Option(
        metavar=choices(OutlierMode),
        help="exclude: leave flagged spans (contacts, bumps) out of the fit and report "
        "them; keep: calibrate on them too.")] = OutlierMode.exclude.value,
    outlier_sigma: Annotated[float, typer.Option(
        "--outlier-sigma", min=1.0,
        help="A sample is an outlier this many robust sigmas beyond the model.")] = 8.0,
    report: Annotated[Path | None, typer.Option(
        "--report", metavar="DIR",
        help="Write report.json, report.md and figures here (default: next to --out, "
        "CALIBRATED_report/).", show_default=False)] = None,
    fmt: Annotated[OutputFormat, typer.Option("--format", help="stdout format.")
                   ] = OutputFormat.table,
    method: Annotated[MethodChoice, typer.Option(
        help="Envelope method for the fit and the comparison.")] = MethodChoice.exact,
    jobs: Annotated[int, typer.Option(
        "--jobs", "-j", min=0, help="Worker processes for the detector runs; 0: one per "
        "CPU.")] = 0,
    scheduler: SchedulerOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Calibrate the uncertainty box from free-motion logs.

    Writes a config whose box makes every sample of the logs fall inside the filtered
    envelope, as tight as possible: set-membership identification of the uncertain
    parameters (level 2, linear programs), then the smallest disturbance [d] per joint
    (level 1), widened by --margin. Spans the model cannot explain (a contact) are
    flagged as outliers, not swallowed. Exit codes: 0 calibrated, 2 bad input (or logs
    that no robot in the declared box explains), 3 internal error.
    """
    set_verbosity(verbose)
    import json

    from iacli.calibration import CalibrationOptions
    from iacli.calibration.calibrate import outlier_messages, validate_options
    from iacli.calibration.evaluate import flagged_spans
    from iacli.config import load_config
    from iacli.reports.calibrate_report import report_dict, summary_table, write_report
    from iacli.reports.detect_report import json_safe

    m = parse_margin(margin)
    cfg = load_config(config)
    held = list(hold_out or [])
    rep_dir = _check_paths(config, cfg.robot.urdf, out, report, [*logs], held)
    opts = CalibrationOptions(level=level, margin=m, friction=friction,
                              method=method.value, outliers=outliers,
                              outlier_threshold=outlier_sigma, noise=noise, form=form)
    validate_options(opts)
    made = _make_report_dir(rep_dir)     # fail before the work, not after it
    try:
        res, comps = _calibrate_and_compare(cfg, list(logs), held, opts, out, method.value,
                                            jobs, scheduler, quiet)
    except BaseException:
        for d in made:                   # nothing written: no empty directories of this run
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
        raise
    # the outlier spans, now that the calibrated detector has seen them
    res.flagged = flagged_spans(res.outliers, comps)
    res.warnings += _echo(outlier_messages(res.outliers, opts.outliers, res.flagged))
    inputs = {"config": config, "urdf": cfg.robot.urdf, "calibrated": out,
              **{f"log{i + 1}": p for i, p in enumerate(logs)},
              **{f"hold_out{i + 1}": p for i, p in enumerate(held)}}
    data = report_dict(res, comps, inputs, out)
    write_report(rep_dir, data, comps, cfg.joints)
    if fmt is OutputFormat.json:
        typer.echo(json.dumps(json_safe(data), indent=2, allow_nan=False))
    else:
        typer.echo(summary_table(data))
        typer.echo(f"  report: {rep_dir / 'report.md'}")
