"""``iacli detect`` and ``iacli simulate`` (registered on the app in :mod:`iacli.cli.main`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from iacli.cli.main import (
    ConfigArg,
    MethodChoice,
    OutputFormat,
    VerboseOpt,
    _log_level,
    app,
    handle_errors,
)
from iacli.errors import EXIT_FOUND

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


@app.command()
@handle_errors
def detect(
    config: ConfigArg,
    logs: Annotated[list[Path], typer.Argument(
        help="Logs: .csv, ROS 1 .bag, ROS 2 bag (directory, .db3, .mcap), plain .mcap.",
        metavar="LOG...", show_default=False)],
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR",
        help="Write report.json, envelope.csv, report.md + PNGs and report.mcap here (one "
        "subdirectory per log and summary.json when several logs are given).")] = None,
    fmt: Annotated[OutputFormat, typer.Option("--format", help="stdout format.")
                   ] = OutputFormat.table,
    method: Annotated[MethodChoice, typer.Option(
        help="exact: tightest envelope for the box; ianea: the paper's interval "
        "Newton-Euler (wider, faster).")] = MethodChoice.exact,
    jobs: Annotated[int, typer.Option(
        "--jobs", "-j", min=0, help="Worker processes for the envelope of long logs (one "
        "BLAS thread each); 0: one per available CPU.")] = 0,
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
    _log_level(verbose)
    import json

    from iacli.config import load_config
    from iacli.detection.detector import Detector
    from iacli.dynamics.model import build_model
    from iacli.errors import LogError, UsageError
    from iacli.reports.detect_report import (
        events_table,
        json_safe,
        run_and_report,
        write_json,
    )

    cfg = load_config(config)
    if out is not None and out.exists() and not out.is_dir():
        raise UsageError(f"{out}: --out must be a directory")
    for p in logs:
        if not p.exists():
            raise LogError(f"{p}: log not found")
    det = Detector(build_model(cfg), method.value, jobs)
    reports: list[dict[str, Any]] = []
    dirs: list[str] = []
    used: set[str] = set()
    for p in logs:
        sub = None
        if out is not None:
            if len(logs) == 1:
                sub = out
            else:
                name, k = p.name, 1
                while name in used:
                    k += 1
                    name = f"{p.name}.{k}"
                used.add(name)
                sub = out / name
        dirs.append(str(sub.relative_to(out)) if sub is not None and out is not None else "")
        prog = _Progress(p.name, not quiet)
        try:
            _, data = run_and_report(det, p, config, sub, prog)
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


@app.command()
@handle_errors
def simulate(
    config: ConfigArg,
    out: Annotated[Path, typer.Option("--out", "-o", metavar="DIR",
                                      help="Directory for the logs and ground_truth.json.")],
    duration: Annotated[float, typer.Option(min=0.5, help="Log length, s.")] = 10.0,
    seed: Annotated[int, typer.Option(help="Seeds the robot, motion, noise.")] = 0,
    params: Annotated[str, typer.Option(
        help="True parameters: random (inside the box), vertex (a box corner) or "
        "nominal.")] = "random",
    formats: Annotated[str, typer.Option(
        help="Comma-separated: csv, ros1 (.bag), ros2-mcap, ros2-sqlite3 (rosbag2 "
        "directories), mcap.")] = "csv",
    torque: Annotated[float, typer.Option(
        help="Peak external torque of the injected collisions, N·m.")] = 25.0,
    robot_seed: Annotated[int | None, typer.Option(
        "--robot-seed", help="Seeds the true parameters alone (default: --seed): the same "
        "robot with other motions, e.g. logs to calibrate on.", show_default=False)] = None,
    verbose: VerboseOpt = False,
) -> None:
    """Simulate logs with known collisions: a robot whose true parameters lie in the box
    tracks a random motion under a computed-torque controller at 2 ms with bounded noise.

    Writes <out>/free.* (free motion), <out>/collision.* (a short hit at 20 % and a slow
    push over 60-80 % of the log on the middle two joints; same robot, motion and noise)
    and ground_truth.json (true parameters, collisions, self-checks and the envelope check
    of the written numbers). Exit codes: 0 success, 2 bad input.
    """
    _log_level(verbose)
    from iacli.config import load_config
    from iacli.errors import UsageError
    from iacli.simulation import default_collisions, write_sample_set

    if params not in ("random", "vertex", "nominal"):
        raise UsageError(f"--params: expected random, vertex or nominal, got {params!r}")
    cfg = load_config(config)
    fmts = [f.strip() for f in formats.split(",") if f.strip()]
    t0 = 1.0
    truth: Any = params
    if robot_seed is not None:
        import numpy as np

        from iacli.simulation import draw_true_params

        truth = draw_true_params(cfg, params,  # type: ignore[arg-type]
                                 rng=np.random.default_rng(robot_seed))
    doc = write_sample_set(cfg, out, [("free", []), ("collision",
                                                     default_collisions(cfg, duration, t0,
                                                                        torque))],
                           formats=fmts, seed=seed, t0=t0, duration=duration,
                           true_params=truth)
    for entry in doc["logs"].values():
        exits = entry["envelope_check"]["exact"]["exits"]
        det = ", ".join(f"{e['kind']} at {e['t_start']:.3f} s: "
                        + ("not visible" if e["delay"] is None else
                           f"leaves the envelope after {1e3 * e['delay']:.0f} ms")
                        for e in exits) or "free motion, inside the envelope"
        typer.echo(f"{out / entry['files'][0]}: {det}")
