"""``iacli detect``: replay logs through the filtered interval collision detector."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import (
    ConfigArg,
    DecimateOpt,
    MethodChoice,
    OutputFormat,
    ReportLevel,
    ReportOpt,
    VerboseOpt,
    set_verbosity,
)
from iacli.errors import EXIT_FOUND

app = typer.Typer()

EXIT_COLLISION = EXIT_FOUND


class _Progress:
    """A one-line sample counter on stderr (only on a terminal)."""

    def __init__(self, name: str, enabled: bool) -> None:
        self.name = name
        self.enabled = enabled and sys.stderr.isatty()
        self.last = 0

    def __call__(self, samples: int) -> None:
        if self.enabled and samples - self.last >= 50_000:
            self.last = samples
            sys.stderr.write(f"\r{self.name}: {samples} samples")
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled and self.last:
            sys.stderr.write("\r" + " " * (len(self.name) + 24) + "\r")
            sys.stderr.flush()


def _report_dirs(logs: list[Path], out: Path | None) -> list[Path | None]:
    """The report directory of each log: ``out`` itself for one log, else ``out/<log
    name>`` (``.2``, ``.3``, ... for repeated names); ``None`` without ``out``."""
    if out is None:
        return [None for _ in logs]
    if len(logs) == 1:
        return [out]
    used: set[str] = set()
    subs: list[Path | None] = []
    for p in logs:
        name, k = p.name, 1
        while name in used:
            k += 1
            name = f"{p.name}.{k}"
        used.add(name)
        subs.append(out / name)
    return subs


def _checked_outputs(config: Path, cfg: Any, logs: list[Path], out: Path | None
                     ) -> list[Path | None]:
    """The report directory of each log (:func:`_report_dirs`), once the logs exist and
    no report file would replace an input (before anything is written)."""
    from iacli.errors import LogError, UsageError
    from iacli.io.guard import refuse_overwrite

    inputs = (config, cfg.robot.urdf, *logs)
    if out is not None:
        refuse_overwrite("--out", out, inputs, ("summary.json",))
    if out is not None and out.exists() and not out.is_dir():
        raise UsageError(f"{out}: --out must be a directory")
    for p in logs:
        if not p.exists():
            raise LogError(f"{p}: log not found")
    subs = _report_dirs(logs, out)
    names = ("envelope.csv", "report.json", "report.md", "report.mcap",
             "foxglove-layout.json", *(f"{j}.png" for j in cfg.joints))
    for sub in subs:
        if sub is not None:
            refuse_overwrite("--out", sub, inputs, names)
    return subs


def _detect_and_report(det: Any, log_path: Path, config_path: Path, out: Path | None,
                       progress: _Progress, options: dict[str, Any]) -> dict[str, Any]:
    """Run the detector on one log (:func:`iacli.app.detect.detect_log`) and, with ``out``,
    write its report there while the log streams; returns the report's JSON content."""
    from iacli.app.detect import detect_log
    from iacli.reports.detect_report import DetectReport, result_dict

    report: DetectReport | None = None

    def sinks() -> tuple[Any, ...]:
        nonlocal report
        assert out is not None
        report = DetectReport(out, det.cfg.joints, det.unit, urdf=det.cfg.robot.urdf,
                              **options)
        return report.sinks

    try:
        run = detect_log(det, log_path, config_path, sinks if out is not None else None,
                         progress)
    except BaseException:
        if report is not None:
            report.abort()
        raise
    data = result_dict(run.result, run.inputs)
    if report is not None:
        report.write(run.result, data)
    return data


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
    fmt: Annotated[OutputFormat, typer.Option("--format", help="stdout format.")
                   ] = OutputFormat.table,
    method: Annotated[MethodChoice, typer.Option(
        help="exact: tightest envelope for the box; ianea: the paper's interval "
        "Newton-Euler (wider, faster).")] = MethodChoice.exact,
    jobs: Annotated[int, typer.Option(
        "--jobs", "-j", min=0, help="Parallel workers for long logs (per-sample form: "
        "processes, one BLAS thread each; momentum form: threads computing the next "
        "block's rows); same results; 0: one per available CPU.")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q",
                                        help="No progress counter on stderr.")] = False,
    verbose: VerboseOpt = False,
) -> None:
    """Replay logs through the filtered interval collision detector.

    A sample whose filtered signal (detection.signal: torque or current) leaves its
    filtered guaranteed envelope on any joint is a collision; in free motion inside the
    declared uncertainty no alarm is possible. Exit codes: 0 no collision, 1 collision
    detected, 2 bad input (including a log without a usable sample), 3 internal error.
    """
    set_verbosity(verbose)
    import json

    from iacli.config import load_config
    from iacli.detection.detector import Detector
    from iacli.dynamics.model import build_model
    from iacli.reports.detect_report import events_table, json_safe, write_json

    cfg = load_config(config)
    subs = _checked_outputs(config, cfg, logs, out)
    det = Detector(build_model(cfg), method.value, jobs)
    reports: list[dict[str, Any]] = []
    dirs: list[str] = []
    for p, sub in zip(logs, subs, strict=True):
        dirs.append(str(sub.relative_to(out)) if sub is not None and out is not None else "")
        prog = _Progress(p.name, not quiet)
        try:
            data = _detect_and_report(det, p, config, sub, prog,
                                      {"level": report_level.value, "decimate": decimate})
        finally:
            prog.done()
        for w in data["warnings"]:
            typer.echo(f"iacli: warning: {p}: {w}", err=True)
        reports.append(data)
        if fmt is OutputFormat.table:
            typer.echo(events_table(data))
    collision = any(r["collision"] for r in reports)
    summary = {"command": "detect", "collision": collision,
               "logs": [{"log": r["log"], "report": name, "collision": r["collision"],
                         "events": len(r["events"])} for r, name in zip(reports, dirs,
                                                                         strict=True)]}
    if fmt is OutputFormat.json:
        typer.echo(json.dumps(json_safe(reports[0] if len(reports) == 1 else
                                        {**summary, "reports": reports}), indent=2,
                              allow_nan=False))
    if out is not None and len(logs) > 1:
        write_json(out / "summary.json", summary)
    elif out is not None and (out / "summary.json").is_file():
        (out / "summary.json").unlink()   # stale, from an earlier run with several logs
    if collision:
        raise typer.Exit(EXIT_COLLISION)
