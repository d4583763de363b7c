"""summary.json and summary.md of a run over several logs (``iacli detect LOG...``).

Rows are :func:`iacli.fleet.detect.summary_row` dicts: log, report directory, status
(``ok``, ``bad_input``, ``failed``), error, exit code, samples, collision, events, first
event (s), peak excess (signal unit), the task's time (s).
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


def _unit(u: str | None) -> str:
    return "A" if u == "current" else "N·m"


def summary_markdown(summary: dict[str, Any]) -> str:
    """summary.md: one table row per log."""
    c = summary["counts"]
    lines = ["# iacli detect: summary", "",
             f"{summary['logs_total']} logs: {summary['collisions']} with a collision, "
             f"{c['bad_input']} bad input, {c['failed']} failed; exit code "
             f"{summary['exit_code']}; {summary['elapsed_s']:.1f} s"
             + (f" on `{summary['scheduler']}`" if summary["scheduler"] else "") + ".", "",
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
