"""``detect`` over many logs: one isolated task per log (:mod:`iacli.fleet.runner`), here or
on a Dask cluster, each writing its own report; the summary of the whole run.

A task opens the log, runs the detector and, with a report directory, writes the log's
report there (report.json, envelope.csv, ...; removed again if the run fails midway). On a
cluster the *workers* read the logs and write the reports, so logs, config, URDF and
``out`` must be at the same paths on every worker (a shared file system; with
``--scheduler local:N`` this machine's disk).

Aggregate exit code (:func:`fleet_exit_code`): 1 if any log shows a collision; else 3 if
any log failed with an internal error (or its worker died twice); else 2 if any log was bad
input; else 0.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from iacli.errors import EXIT_FOUND
from iacli.fleet.runner import TaskOutcome, run_exit_code, run_tasks


@dataclass(frozen=True)
class DetectTask:
    """One log to replay: ``report``: keyword options of
    :class:`~iacli.reports.detect_report.DetectReport` (level, decimate, ...)."""

    config: Path
    log: Path
    out: Path | None = None
    method: str = "exact"
    jobs: int = 1
    report: dict[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        return self.log.name


@functools.lru_cache(maxsize=4)
def _detector(config: str, digests: tuple[str, str], method: str, jobs: int) -> Any:
    """The detector of a config, built once per process (``digests``: SHA-256 of the
    config file and of its URDF, so an edited file is rebuilt)."""
    from iacli.config import load_config
    from iacli.detection.detector import Detector
    from iacli.dynamics.model import build_model

    return Detector(build_model(load_config(Path(config))), method, jobs)


def detector_for(config: Path, method: str = "exact", jobs: int = 1) -> Any:
    """The :class:`~iacli.detection.detector.Detector` of ``config`` (cached per process
    while neither the config nor its URDF changes; raises their errors)."""
    from iacli.io.hashing import sha256_path

    path, digest = str(config.resolve()), sha256_path(config)
    urdf = _urdf_of(path, digest)
    return _detector(path, (digest, sha256_path(urdf)), method, jobs)


@functools.lru_cache(maxsize=16)
def _urdf_of(config: str, digest: str) -> Path:
    """The URDF a config names (parsed once per config content and process)."""
    from iacli.config import load_config

    return load_config(Path(config)).robot.urdf


def detect_one(task: DetectTask,
               progress: Callable[[int, float | None], None] | None = None
               ) -> dict[str, Any]:
    """Replay ``task.log`` and, with ``task.out``, write its report there; returns the
    report's JSON content (report.json)."""
    from iacli.app.detect import detect_log
    from iacli.reports.detect_report import DetectReport, result_dict

    det = detector_for(task.config, task.method, task.jobs)
    report: DetectReport | None = None

    def sinks() -> tuple[Any, ...]:
        nonlocal report
        assert task.out is not None
        report = DetectReport(task.out, det.cfg.joints, det.unit, urdf=det.cfg.robot.urdf,
                              merge_gap=det.spec.merge_gap, **task.report)
        return report.sinks

    try:
        run = detect_log(det, task.log, task.config, sinks if task.out is not None else None,
                         progress)
    except BaseException:
        if report is not None:
            report.abort()
        raise
    data = result_dict(run.result, run.inputs)
    return data if report is None else report.write(run.result, data)


def fleet_exit_code(outcomes: Sequence[TaskOutcome[DetectTask]]) -> int:
    """The run's exit code (module doc)."""
    return run_exit_code(outcomes, lambda o: bool(o.value is not None and o.value["collision"]))


def detect_logs(config: Path, logs: Sequence[Path], outs: Sequence[Path | None] | None = None,
                *, method: str = "exact", jobs: int = 1, report: dict[str, Any] | None = None,
                client: Any = None,
                on_done: Callable[[TaskOutcome[DetectTask], int], None] | None = None
                ) -> list[TaskOutcome[DetectTask]]:
    """Replay every log through the detector of ``config`` (``outs``: each log's report
    directory, or ``None``), here one after the other or, with ``client`` (a
    ``distributed.Client``), one task per log on its cluster (paths made absolute, one
    job per log). One outcome per log, in order; a log's bad input or failure is its
    outcome and does not stop the others."""
    outs = list(outs) if outs is not None else [None] * len(logs)
    if client is not None:      # workers have their own working directories
        config, logs = config.resolve(), [p.resolve() for p in logs]
        outs = [None if o is None else o.resolve() for o in outs]
        jobs = 1                # a worker runs one log at a time (and may not fork)
    tasks = [DetectTask(config, p, o, method, jobs, dict(report or {}))
             for p, o in zip(logs, outs, strict=True)]
    return run_tasks(detect_one, tasks, client=client, on_done=on_done)


def summary_row(outcome: TaskOutcome[DetectTask], report_dir: str,
                shown: str | None = None) -> dict[str, Any]:
    """One log's line of summary.json: status, error, samples, collision, events, first
    event (s, log time), peak excess (signal unit) and the task's time (s); ``shown``: the
    log's path as the user gave it (default: the task's)."""
    d = outcome.value or {}
    events = d.get("events", [])
    error = None if outcome.error is None else " ".join(outcome.error.split())[:2000]
    return {"log": shown or str(outcome.item.log), "report": report_dir if d else "",
            "status": outcome.status, "error": error,
            "exit_code": EXIT_FOUND if d.get("collision") else outcome.exit_code,
            "samples": d.get("samples", {}).get("processed"),
            "collision": d.get("collision"), "events": len(events) if d else None,
            "first_event_s": events[0]["t_start"] if events else None,
            "peak_excess": max((e["peak_excess"] for e in events), default=None),
            "unit": d.get("signal", {}).get("unit"), "elapsed_s": outcome.elapsed_s}
