"""summary.json and summary.md of a run over several logs (``iacli detect LOG...``) or
trajectories (``iacli scale -t A -t B``).

Rows are :func:`iacli.fleet.detect.summary_row` dicts (log, report directory, status
``ok`` / ``bad_input`` / ``failed``, error, exit code, samples, collision, events, first
event (s), peak excess (signal unit), the task's time (s)) or
:func:`iacli.fleet.scale.scale_summary_row` dicts (trajectory, ..., feasible, ``c``,
durations before / after (s)).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from iacli.io.atomic import atomic_open
from iacli.reports.detect_report import shown_path, write_json


def summary_dict(rows: list[dict[str, Any]], exit_code: int, elapsed_s: float,
                 scheduler: str | None) -> dict[str, Any]:
    """The content of summary.json."""
    count = {s: sum(r["status"] == s for r in rows) for s in ("ok", "bad_input", "failed")}
    return {"command": "detect", "collision": any(bool(r["collision"]) for r in rows),
            "exit_code": exit_code, "logs_total": len(rows), "counts": count,
            "collisions": sum(bool(r["collision"]) for r in rows),
            "scheduler": scheduler, "elapsed_s": elapsed_s, "logs": rows}


def _cell(text: str) -> str:
    """Text for one table cell: one line, ``|`` escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _run_line(summary: dict[str, Any], findings: str) -> str:
    """The run in one sentence: ``findings``, bad inputs, failures, exit code, time."""
    c = summary["counts"]
    where = f" on `{summary['scheduler']}`" if summary["scheduler"] else ""
    return (f"{findings}, {c['bad_input']} bad input, {c['failed']} failed; exit code "
            f"{summary['exit_code']}; {summary['elapsed_s']:.1f} s{where}.")


def _unit(u: str | None) -> str:
    return "A" if u == "current" else "N·m"


def summary_markdown(summary: dict[str, Any]) -> str:
    """summary.md: one table row per log."""
    lines = ["# iacli detect: summary", "",
             _run_line(summary, f"{summary['logs_total']} logs: {summary['collisions']} "
                       "with a collision"), "",
             "| log | samples | collision | events | first event [s] | peak excess | time [s] "
             "| report |", "|---|---|---|---|---|---|---|---|"]
    for r in summary["logs"]:
        if r["status"] != "ok":
            what = "bad input" if r["status"] == "bad_input" else "FAILED"
            lines.append(f"| `{_cell(shown_path(r['log']))}` | - | {what}: "
                         f"{_cell(r['error'])} | - | - | - | "
                         f"{r['elapsed_s']:.2f} | - |")
            continue
        first = "-" if r["first_event_s"] is None else f"{r['first_event_s']:.3f}"
        peak = "-" if r["peak_excess"] is None else f"{r['peak_excess']:.4g} {_unit(r['unit'])}"
        rep = f"[{r['report']}]({r['report']}/report.md)" if r["report"] else "-"
        lines.append(f"| `{_cell(shown_path(r['log']))}` | {r['samples']} | "
                     f"{'**yes**' if r['collision'] else 'no'} | {r['events']} | {first} | "
                     f"{peak} | {r['elapsed_s']:.2f} | {rep} |")
    return "\n".join(lines) + "\n"


def write_summary(out: Path, summary: dict[str, Any]) -> None:
    """summary.json and summary.md in ``out``."""
    write_json(out / "summary.json", summary)
    with atomic_open(out / "summary.md") as fh:
        fh.write(summary_markdown(summary))


def scale_summary_dict(rows: list[dict[str, Any]], exit_code: int, elapsed_s: float,
                       scheduler: str | None) -> dict[str, Any]:
    """The content of summary.json of ``scale`` over several trajectories."""
    count = {s: sum(r["status"] == s for r in rows) for s in ("ok", "bad_input", "failed")}
    return {"command": "scale", "exit_code": exit_code, "trajectories_total": len(rows),
            "counts": count, "infeasible": sum(r["feasible"] is False for r in rows),
            "scheduler": scheduler, "elapsed_s": elapsed_s, "trajectories": rows}


def scale_summary_markdown(summary: dict[str, Any]) -> str:
    """summary.md of ``scale``: one table row per trajectory."""
    lines = ["# iacli scale: summary", "",
             _run_line(summary, f"{summary['trajectories_total']} trajectories: "
                       f"{summary['infeasible']} infeasible"), "",
             "| trajectory | feasible | c | duration before [s] | duration after [s] "
             "| time [s] | report |", "|---|---|---|---|---|---|---|"]
    for r in summary["trajectories"]:
        name = f"`{_cell(shown_path(r['trajectory']))}`"
        if r["status"] != "ok":
            what = "bad input" if r["status"] == "bad_input" else "FAILED"
            lines.append(f"| {name} | {what}: {_cell(r['error'])} | - | - | - | "
                         f"{r['elapsed_s']:.2f} | - |")
        elif not r["feasible"]:
            lines.append(f"| {name} | **no**: {_cell(r['message'])} | - | - | - | "
                         f"{r['elapsed_s']:.2f} | - |")
        else:
            rep = f"[{r['report']}]({r['report']}/report.md)" if r["report"] else "-"
            lines.append(f"| {name} | yes | {r['c']:.4f} | {r['duration_before_s']:.3f} | "
                         f"{r['duration_after_s']:.3f} | {r['elapsed_s']:.2f} | {rep} |")
    return "\n".join(lines) + "\n"


def write_scale_summary(out: Path, summary: dict[str, Any]) -> None:
    """summary.json and summary.md of ``scale`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "summary.json", summary)
    with atomic_open(out / "summary.md") as fh:
        fh.write(scale_summary_markdown(summary))
