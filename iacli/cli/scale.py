"""``iacli scale``: the largest robust uniform speed factor, or a robust TOPP retiming."""

from __future__ import annotations

import glob
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import (
    ConfigArg,
    OutputFormat,
    ScaleMethod,
    SchedulerOpt,
    VerboseOpt,
    set_verbosity,
)
from iacli.cli.progress import Progress, report_dirs

app = typer.Typer()

_NAMES = ("report.json", "report.md", "trajectory.csv", "torques.png")


@app.command()
@handle_errors
def scale(
    config: ConfigArg,
    trajectory: Annotated[list[Path] | None, typer.Option(
        "--trajectory", "-t", metavar="TRAJ.csv",
        help="Trajectory CSV (several: -t A.csv -t B.csv, or a quoted glob 'runs/*.csv'); "
        "default: the config's trajectory: section.")] = None,
    method: Annotated[ScaleMethod, typer.Option(
        help="exact: largest uniform factor for the exact envelope; split: the paper's "
        "c^2[tau_a] + c[tau_b] + [tau_p] with the correct root rule; topp: robust "
        "time-optimal retiming of the same path (TOPP-RA).")] = ScaleMethod.EXACT,
    fmt: Annotated[OutputFormat, typer.Option("--format", help="stdout format.")
                   ] = OutputFormat.table,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR",
        help="Write report.json, trajectory.csv (the scaled motion), report.md and "
        "torques.png here (one subdirectory per trajectory and summary.json / summary.md "
        "when several are given).")] = None,
    scheduler: SchedulerOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q",
                                        help="No progress line on stderr.")] = False,
    verbose: VerboseOpt = False,
) -> None:
    """Largest uniform speed factor c that keeps every torque within the limits for the
    whole parameter box (q_new(t) = q(c t); c > 1 speeds up).

    Exit codes: 0 success, 1 infeasible at any speed, 2 bad input. With several
    trajectories each is scaled on its own (a bad one does not stop the others): 1 if any
    is infeasible, else 3 if any failed, else 2 if any was bad input, else 0.
    """
    set_verbosity(verbose)
    trajs = _expand(trajectory or [])
    if len(trajs) <= 1:                # one motion: here, its report directly in --out
        if scheduler is not None:
            typer.echo("iacli: warning: one trajectory: scaled here (--scheduler is for "
                       "several)", err=True)
        _scale_one(config, trajs[0] if trajs else None, method, fmt, out)
        return
    code = _scale_many(config, trajs, method, fmt, out, scheduler, Progress(
        len(trajs), not quiet, "trajectories"))
    if code:
        raise typer.Exit(code)


def _expand(paths: list[Path]) -> list[Path]:
    """Each path as given, or the sorted files a (quoted) glob pattern matches."""
    from iacli.errors import UsageError

    out: list[Path] = []
    for p in paths:
        if not p.exists() and glob.has_magic(str(p)):
            found = sorted(glob.glob(str(p)))
            if not found:
                raise UsageError(f"--trajectory {p}: the pattern matches no file")
            out += [Path(f) for f in found]
        else:
            out.append(p)
    return out


def _scale_one(config: Path, trajectory: Path | None, method: ScaleMethod, fmt: OutputFormat,
               out: Path | None) -> None:
    """One motion: the table (or JSON) on stdout and, with ``out``, its report there."""
    import json

    from iacli.app.scale import run_scale, scale_input
    from iacli.config import load_config
    from iacli.errors import UsageError
    from iacli.io.guard import refuse_overwrite
    from iacli.reports.scale_report import scale_document, scale_table, write_scale_files
    from iacli.scaling.uniform import InfeasibleError

    cfg = load_config(config)
    if out is not None:
        refuse_overwrite("--out", out, (config, cfg.robot.urdf, trajectory), _NAMES)
    job = scale_input(cfg, config, trajectory)
    if out is not None and out.exists() and not out.is_dir():
        raise UsageError(f"{out}: --out must be a directory")
    try:
        run = run_scale(job, method.value)
    except InfeasibleError as exc:
        if fmt is OutputFormat.json:
            typer.echo(json.dumps({"command": "scale", "feasible": False, "message": str(exc),
                                   "joint": exc.joint, "time": exc.time,
                                   "excess": exc.excess}, indent=2))
        raise      # handle_errors: "iacli: MESSAGE" on stderr, exit 1 (InfeasibleError)
    rep = scale_document(run)
    typer.echo(json.dumps(rep, indent=2) if fmt is OutputFormat.json else scale_table(rep))
    if out is not None:
        write_scale_files(out, run, rep)
        for name in ("summary.json", "summary.md"):    # stale, from a run with several
            (out / name).unlink(missing_ok=True)


def _scale_many(config: Path, trajs: list[Path], method: ScaleMethod, fmt: OutputFormat,
                out: Path | None, scheduler: str | None, prog: Progress) -> int:
    """Several motions, each an isolated task (here or on Dask); one line per motion,
    summary.json / summary.md with ``out``; returns the exit code."""
    import json

    from iacli.config import load_config
    from iacli.dynamics.model import build_model
    from iacli.errors import UsageError
    from iacli.fleet.scale import scale_exit_code, scale_summary_row, scale_trajectories
    from iacli.io.guard import refuse_overwrite
    from iacli.reports.detect_report import json_safe
    from iacli.reports.fleet_summary import scale_summary_dict, write_scale_summary

    cfg = load_config(config)
    cfg.require_limits("scale")       # the config's own errors once, up front
    build_model(cfg)
    inputs = (config, cfg.robot.urdf, *trajs)
    if out is not None:
        refuse_overwrite("--out", out, inputs, ("summary.json", "summary.md"))
        if out.exists() and not out.is_dir():
            raise UsageError(f"{out}: --out must be a directory")
    subs = report_dirs(trajs, out, reserved=("summary.json", "summary.md"))
    for sub in subs:
        if sub is not None:
            refuse_overwrite("--out", sub, inputs, _NAMES)
    dirs = ["" if sub is None or out is None else str(sub.relative_to(out)) for sub in subs]
    rows: list[dict[str, Any]] = [{} for _ in trajs]

    def done(o: Any, k: int) -> None:      # each result as it comes (any order on Dask)
        prog.log_done(k)
        rows[o.index] = scale_summary_row(o, dirs[o.index], shown=str(trajs[o.index]))
        prog.close()
        _echo(rows[o.index], fmt)

    t0 = time.monotonic()
    try:
        if scheduler is None:
            outcomes = scale_trajectories(config, trajs, subs, method=method.value,
                                          on_done=done)
        else:
            from iacli.fleet.cluster import dask_client

            with dask_client(scheduler) as client:
                outcomes = scale_trajectories(config, trajs, subs, method=method.value,
                                              client=client, on_done=done)
    finally:
        prog.close()
    code = scale_exit_code(outcomes)
    for r, sub in zip(rows, subs, strict=True):
        if sub is not None and not r["feasible"]:
            _remove_report(sub)            # an earlier run's report of this file
    summary = scale_summary_dict(rows, code, time.monotonic() - t0, scheduler)
    if fmt is OutputFormat.json:
        typer.echo(json.dumps(json_safe({**summary, "reports": [o.value for o in outcomes]}),
                              indent=2, allow_nan=False))
    if out is not None:
        write_scale_summary(out, summary)
    return code


def _echo(r: dict[str, Any], fmt: OutputFormat) -> None:
    """One trajectory's result: its line on stdout (``--format table``), or its one error
    line on stderr."""
    from iacli.cli.exits import one_line

    path = r["trajectory"]
    if r["status"] != "ok":
        label = "error: " if r["status"] == "bad_input" else ""
        err = r["error"] if path in r["error"] else f"{path}: {r['error']}"
        if r["status"] == "failed":
            err += " (a bug: please report it; -v shows the traceback)"
        typer.echo(one_line(f"iacli: {label}{err}"), err=True)
    elif fmt is OutputFormat.table:
        if not r["feasible"]:
            typer.echo(f"{path}: {r['message']}")
        else:
            how = "TOPP retiming" if r["method"] == "topp" else "uniform"
            typer.echo(f"{path}: c = {r['c']:.4f} (robust uniform factor), duration "
                       f"{r['duration_before_s']:.3f} s -> {r['duration_after_s']:.3f} s "
                       f"({how})")


def _remove_report(sub: Path) -> None:
    """The report files an earlier run left in ``sub`` (this run wrote none there)."""
    import contextlib

    for name in _NAMES:
        (sub / name).unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        sub.rmdir()
