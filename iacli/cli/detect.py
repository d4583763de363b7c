"""``iacli detect``: replay logs through the filtered interval collision detector."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import (
    ConfigArg,
    DecimateOpt,
    EventPagesOpt,
    MethodChoice,
    OutputFormat,
    QuietOpt,
    ReportLevel,
    ReportOpt,
    SchedulerOpt,
    VerboseOpt,
    set_verbosity,
)
from iacli.cli.progress import Progress, report_dirs

app = typer.Typer()


def _checked_outputs(config: Path, cfg: Any, logs: list[Path], out: Path | None
                     ) -> list[Path | None]:
    """The report directory of each log (:func:`iacli.cli.progress.report_dirs`), once a
    single log exists and no report file would replace an input (before anything is
    written)."""
    from iacli.errors import LogError, UsageError
    from iacli.io.guard import refuse_overwrite

    inputs = (config, cfg.robot.urdf, *logs)
    if out is not None:
        refuse_overwrite("--out", out, inputs, ("summary.json", "summary.md"))
    if out is not None and out.exists() and not out.is_dir():
        raise UsageError(f"{out}: --out must be a directory")
    if len(logs) == 1 and not logs[0].exists():   # several: each missing log is reported
        raise LogError(f"{logs[0]}: log not found")
    subs = report_dirs(logs, out)
    names = ("envelope.csv", "report.json", "report.md", "report.mcap",
             "foxglove-layout.json", *(f"{j}.png" for j in cfg.joints))
    for sub in subs:
        if sub is not None:
            refuse_overwrite("--out", sub, inputs, names)
    return subs


@app.command()
@handle_errors
def detect(
    config: ConfigArg,
    logs: Annotated[list[Path], typer.Argument(
        help="Logs: .csv, ROS 1 .bag, ROS 2 bag (directory, .db3, .mcap), plain .mcap.",
        metavar="LOG...", show_default=False)],
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR",
        help="Write report.json, report.md + PNGs (per joint, per event), envelope.csv, "
        "report.mcap and foxglove-layout.json here (one subdirectory per log and "
        "summary.json when several logs are given).")] = None,
    report_level: ReportOpt = ReportLevel.full,
    decimate: DecimateOpt = 1,
    event_pages: EventPagesOpt = 16,
    fmt: Annotated[OutputFormat, typer.Option("--format", help="stdout format.")
                   ] = OutputFormat.table,
    method: Annotated[MethodChoice, typer.Option(
        help="exact: tightest envelope for the box; ianea: the paper's interval "
        "Newton-Euler (wider, faster).")] = MethodChoice.exact,
    jobs: Annotated[int, typer.Option(
        "--jobs", "-j", min=0, help="Parallel workers for long logs (per-sample form: "
        "processes, one BLAS thread each; momentum form: threads computing the next "
        "block's rows); same results; 0: one per available CPU.")] = 0,
    scheduler: SchedulerOpt = None,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Replay logs through the filtered interval collision detector.

    A sample whose filtered signal (detection.signal: torque or current) leaves its
    filtered guaranteed envelope on any joint is a collision; in free motion inside the
    declared uncertainty no alarm is possible. Exit codes: 0 no collision, 1 collision
    detected, 2 bad input (including a log without a usable sample), 3 internal error.
    With several logs each is replayed on its own (a bad log does not stop the others) and
    the exit code is 1 if any log shows a collision, else 3 if any failed, else 2 if any
    was bad input, else 0; summary.json and summary.md list them.
    """
    set_verbosity(verbose)
    from iacli.config import load_config
    from iacli.fleet.detect import detect_logs, detector_for

    cfg = load_config(config)
    subs = _checked_outputs(config, cfg, logs, out)
    options = {"level": report_level.value, "decimate": decimate, "event_pages": event_pages}
    prog = Progress(len(logs), not quiet)
    t0 = time.monotonic()
    try:
        if scheduler is None:
            detector_for(config, method.value, jobs)   # the config's errors once, up front
            outcomes = _run_local(config, logs, subs, method.value, jobs, options, prog, fmt)
        else:
            from iacli.fleet.cluster import dask_client

            if jobs > 1:
                typer.echo("iacli: warning: --jobs is 1 per log with --scheduler (each "
                           "worker replays one log at a time)", err=True)
            with dask_client(scheduler) as client:
                detector_for(config, method.value, 1)
                outcomes = detect_logs(config, logs, subs, method=method.value,
                                       jobs=1, report=options, client=client,
                                       on_done=lambda o, k: prog.log_done(k))
            prog.close()
            for o, p in zip(outcomes, logs, strict=True):
                _echo_outcome(o, fmt, len(logs), p)
    finally:
        prog.close()
    code = _summarize(outcomes, logs, subs, out, fmt, scheduler, time.monotonic() - t0)
    if code:
        raise typer.Exit(code)


def _run_local(config: Path, logs: list[Path], subs: list[Path | None], method: str, jobs: int,
               options: dict[str, Any], prog: Progress, fmt: OutputFormat) -> list[Any]:
    """The logs one after the other in this process, each reported as it finishes."""
    from iacli.fleet.detect import DetectTask, detect_one
    from iacli.fleet.runner import run_tasks

    def one(task: DetectTask) -> dict[str, Any]:
        prog.start(task.log.name)
        return detect_one(task, prog)

    def done(outcome: Any, k: int) -> None:
        prog.log_done(k)
        prog.close()
        _echo_outcome(outcome, fmt, len(logs))

    tasks = [DetectTask(config, p, o, method, jobs, options) for p, o in zip(logs, subs,
                                                                            strict=True)]
    return run_tasks(one, tasks, on_done=done)


def _echo_outcome(outcome: Any, fmt: OutputFormat, n_logs: int,
                  shown: Path | None = None) -> None:
    """A log's warnings, its table (``--format table``) or, for a log that could not be
    replayed, its one error line; a single local log's error is raised as it always was
    (the CLI's one error handler prints it)."""
    from iacli.cli.exits import one_line
    from iacli.reports.detect_report import events_table

    p = shown or outcome.item.log        # as the user gave it (a worker's is absolute)
    if outcome.status != "ok":
        if n_logs == 1 and outcome.exception is not None:
            raise outcome.exception
        err = outcome.error if str(p) in outcome.error else f"{p}: {outcome.error}"
        label = "error: " if outcome.status == "bad_input" else ""
        if outcome.status != "bad_input" and "internal error" in err:
            err += " (a bug: please report it; -v shows the traceback)"
        typer.echo(one_line(f"iacli: {label}{err}"), err=True)
        return
    for w in outcome.value["warnings"]:
        typer.echo(f"iacli: warning: {p}: {w}", err=True)
    if fmt is OutputFormat.table:
        typer.echo(events_table(outcome.value))


def _summarize(outcomes: list[Any], logs: list[Path], subs: list[Path | None],
               out: Path | None, fmt: OutputFormat, scheduler: str | None,
               elapsed: float) -> int:
    """stdout JSON, summary.json / summary.md (several logs) and the exit code."""
    import json

    from iacli.fleet.detect import fleet_exit_code, summary_row
    from iacli.reports.detect_report import json_safe
    from iacli.reports.fleet_summary import summary_dict, write_summary

    code = fleet_exit_code(outcomes)
    dirs = [str(s.relative_to(out)) if s is not None and out is not None else ""
            for s in subs]
    rows = [summary_row(o, d, str(p)) for o, d, p in zip(outcomes, dirs, logs, strict=True)]
    summary = summary_dict(rows, code, elapsed, scheduler)
    if fmt is OutputFormat.json:
        reports = [o.value for o in outcomes]
        if len(logs) > 1 or reports[0] is not None:   # one log that failed: its line only
            doc = reports[0] if len(logs) == 1 else {**summary, "reports": reports}
            typer.echo(json.dumps(json_safe(doc), indent=2, allow_nan=False))
    if out is not None and len(logs) > 1:
        out.mkdir(parents=True, exist_ok=True)     # every log may have been bad
        write_summary(out, summary)
    elif out is not None:
        for name in ("summary.json", "summary.md"):   # stale, from a run with several logs
            if (out / name).is_file():
                (out / name).unlink()
    return code
