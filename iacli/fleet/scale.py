"""``scale`` over several trajectories: one isolated task per trajectory
(:mod:`iacli.fleet.runner`), here or on a Dask cluster, each writing its own report.

A trajectory that no speed makes safe is a finding of its task (``feasible: false``, exit
1), not an error. Aggregate exit code (:func:`scale_exit_code`): 1 if any trajectory is
infeasible; else 3 if any task failed; else 2 if any trajectory was bad input; else 0. On a
cluster the workers read the files and write the reports (paths made absolute; the same
paths on every worker).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from iacli.errors import EXIT_FOUND
from iacli.fleet.runner import TaskOutcome, run_exit_code, run_tasks


@dataclass(frozen=True)
class ScaleTask:
    """One trajectory CSV to scale with ``config``'s box and limits."""

    config: Path
    trajectory: Path
    out: Path | None = None
    method: str = "exact"

    def __str__(self) -> str:
        return self.trajectory.name


def scale_one(task: ScaleTask) -> dict[str, Any]:
    """Scale ``task.trajectory`` and, with ``task.out``, write its report there; returns
    report.json's content, or for an infeasible motion ``{"feasible": false, ...}``."""
    from iacli.app.scale import run_scale, scale_input
    from iacli.config import load_config
    from iacli.reports.scale_report import scale_document, write_scale_files
    from iacli.scaling.uniform import InfeasibleError

    cfg = load_config(task.config)
    job = scale_input(cfg, task.config, task.trajectory)
    try:
        run = run_scale(job, task.method)  # type: ignore[arg-type]
    except InfeasibleError as exc:
        return {"command": "scale", "feasible": False, "message": str(exc),
                "joint": exc.joint, "time": exc.time, "excess": exc.excess,
                "source": job.source}
    rep = scale_document(run)
    if task.out is not None:
        write_scale_files(task.out, run, rep)
    return rep


def scale_trajectories(config: Path, trajectories: Sequence[Path],
                       outs: Sequence[Path | None] | None = None, *, method: str = "exact",
                       client: Any = None,
                       on_done: Callable[[TaskOutcome[ScaleTask], int], None] | None = None
                       ) -> list[TaskOutcome[ScaleTask]]:
    """Scale every trajectory with ``config`` (``outs``: each one's report directory or
    ``None``), here one after the other or, with ``client`` (a ``distributed.Client``), one
    task each on its cluster. One outcome per trajectory, in order."""
    outs = list(outs) if outs is not None else [None] * len(trajectories)
    if client is not None:
        config, trajectories = config.resolve(), [p.resolve() for p in trajectories]
        outs = [None if o is None else o.resolve() for o in outs]
    tasks = [ScaleTask(config, p, o, method) for p, o in zip(trajectories, outs, strict=True)]
    return run_tasks(scale_one, tasks, client=client, on_done=on_done)


def scale_exit_code(outcomes: Sequence[TaskOutcome[ScaleTask]]) -> int:
    """The run's exit code (module doc)."""
    return run_exit_code(outcomes,
                         lambda o: o.value is not None and not o.value["feasible"])


def scale_summary_row(outcome: TaskOutcome[ScaleTask], report_dir: str,
                      shown: str | None = None) -> dict[str, Any]:
    """One trajectory's line of summary.json: status, error, feasible, method, the robust
    uniform factor ``c``, the durations before and after (s), the task's time (s);
    ``shown``: the trajectory's path as the user gave it (default: the task's)."""
    d = outcome.value or {}
    error = None if outcome.error is None else " ".join(outcome.error.split())[:2000]
    feasible = d.get("feasible")
    return {"trajectory": shown or str(outcome.item.trajectory),
            "method": outcome.item.method,
            "report": report_dir if feasible else "", "status": outcome.status,
            "error": error,
            "exit_code": EXIT_FOUND if feasible is False else outcome.exit_code,
            "feasible": feasible, "c": d.get("c"),
            "duration_before_s": d.get("duration", {}).get("before"),
            "duration_after_s": d.get("duration", {}).get("after"),
            "message": d.get("message"), "elapsed_s": outcome.elapsed_s}
