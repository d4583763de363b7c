"""Reports of ``iacli detect``: report.json, envelope.csv, report.md + PNGs (one per joint,
one per event), report.mcap (:mod:`iacli.reports.detect_mcap`) + foxglove-layout.json.

The per-sample outputs (envelope.csv, report.mcap, the figure buffers) are block sinks fed
while the log streams (:class:`~iacli.detection.detector.BlockSink`), so memory stays flat;
:class:`~iacli.reports.windows.EventWindows` chooses the samples they keep; each file is
written under a temporary name and renamed when complete (atomic).
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli import __version__
from iacli.detection.results import BlockSink, DetectedBlock, DetectionResult
from iacli.io.atomic import AtomicFile, atomic_open
from iacli.io.hashing import sha256_path
from iacli.reports.detect_figures import EventPages, PlotBuffer, ResidualBuffer, joint_figure
from iacli.reports.detect_mcap import McapReport, foxglove_layout
from iacli.reports.windows import EventWindows

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


class EnvelopeCsv:
    """``envelope.csv``: per sample ``t`` and per joint the filtered signal, filtered lower
    and upper bounds, residual (eq. 25) and the flag ``outside`` (0/1); a header row, no
    comment line (the unit and everything else about the run: report.json)."""

    def __init__(self, path: Path, joints: tuple[str, ...], unit: str) -> None:
        self.f = AtomicFile(path)
        cols = ["sample", "t"]
        for j in joints:
            cols += [f"{j}/signal", f"{j}/lower", f"{j}/upper", f"{j}/residual", f"{j}/outside"]
        # a plain CSV (pandas.read_csv reads it as is); the unit is in report.json
        self.f.fh.write(",".join(cols) + "\n")
        self.n = len(joints)

    def push(self, b: DetectedBlock) -> None:
        n = self.n
        arr = np.empty((len(b.t), 2 + 5 * n))
        arr[:, 0] = b.index
        arr[:, 1] = b.t
        arr[:, 2::5] = b.signal
        arr[:, 3::5] = b.lower
        arr[:, 4::5] = b.upper
        arr[:, 5::5] = b.residual
        arr[:, 6::5] = b.excess > 0
        # full precision: the printed values reproduce the outside flags exactly
        fmt = ",".join(["%d", "%.9f"] + ["%.17g", "%.17g", "%.17g", "%.17g", "%d"] * n)
        np.savetxt(self.f.fh, arr, fmt=fmt)

    def close(self) -> None:
        self.f.commit()


def result_dict(result: DetectionResult, inputs: dict[str, Path]) -> dict[str, Any]:
    """The JSON report of one log."""
    rep = result.log
    return {
        "iacli_version": __version__,
        "log": result.path,
        "format": rep.format,
        "collision": result.collision,
        "events": [e.as_dict() for e in result.events],
        "samples": {"read": rep.samples, "processed": result.samples,
                    "skipped": {**rep.skipped}, "skipped_at": rep.skipped_at,
                    "truncated": rep.truncated, "lost": rep.lost},
        "gaps": [vars(g) for g in rep.gaps],
        "interruptions": [{"t_before": a, "t_after": b} for a, b in result.interruptions],
        "duration_s": result.duration_s,
        "t_first": result.t_first,
        "method": result.method,
        "form": result.form,
        "signal": {"unit": result.unit, "joints": list(result.joints)},
        "acceleration_source": result.acceleration_source,
        "filter": result.filter,
        "topics": rep.topics,
        "time_source": rep.time_source,
        "envelope_width": {"mean": dict(zip(result.joints, result.width_mean, strict=False)),
                           "min": dict(zip(result.joints, result.width_min, strict=False))},
        "width_share": {term: dict(zip(result.joints, v, strict=True))
                        for term, v in result.width_share.items()},
        "velocity_noise": (None if result.velocity_noise is None
                           else dict(zip(result.joints, result.velocity_noise, strict=True))),
        "differentiated_acceleration_noise": (
            None if result.accel_noise is None
            else dict(zip(result.joints, result.accel_noise, strict=True))),
        "warnings": [*rep.warnings, *result.warnings],
        "elapsed_s": result.elapsed_s,
        "inputs": {name: {"path": str(p), "sha256": sha256_path(p)} for name, p in inputs.items()},
    }


def json_safe(o: Any) -> Any:
    """``o`` with non-finite floats replaced by ``None`` (strict JSON)."""
    if isinstance(o, float):
        return o if np.isfinite(o) else None
    if isinstance(o, dict):
        return {k: json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        return json_safe(o.item())
    return o


def write_json(path: Path, data: dict[str, Any]) -> None:
    with atomic_open(path) as fh:
        json.dump(json_safe(data), fh, indent=2, default=_json_default, allow_nan=False)
        fh.write("\n")


def _json_default(o: object) -> object:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


REPORT_LEVELS = ("full", "events", "summary")
"""``--report`` levels: ``full`` every sample in envelope.csv / report.mcap (thinned to
every ``decimate``-th outside the event windows), ``events`` only the event windows there,
``summary`` neither file (report.json, report.md and figures only)."""

_ROLES = {"joint_states": "joint states", "controller": "controller state"}
_PAGE = re.compile(r"event-\d{3,}\.png")


def shown_path(path: str | Path) -> str:
    """A path as the user reads it: relative to the working directory when below it."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(p)


def _topics_text(topics: dict[str, str]) -> str:
    return ", ".join(f"{_ROLES.get(role, role)} `{topic}`"
                     for role, topic in topics.items()) or "-"


def _filter_text(f: dict[str, Any]) -> str:
    kind = f.get("kind", "?")
    parts = [f"`{kind}`"]
    if f.get("order"):
        parts.append(f"order {f['order']}")
    if f.get("cutoff_hz"):
        parts.append(f"{f['cutoff_hz']:g} Hz")
    if f.get("delay_s") is not None:
        parts.append(f"delay {1e3 * f['delay_s']:.3g} ms")
    return " ".join(parts)


def _event_rows(data: dict[str, Any], unit: str) -> list[str]:
    lines = ["| # | start [s] | end [s] | duration [ms] | joints | peak excess (joint) "
             "| of its width |", "|---|---|---|---|---|---|---|"]
    t0 = _t0(data)
    for i, e in enumerate(data["events"], 1):
        lines.append(f"| {i} | {e['t_start'] - t0:.3f} | {e['t_end'] - t0:.3f} | "
                     f"{1e3 * e['duration']:.0f} | "
                     f"{', '.join(e['joints'])} | {e['peak_excess']:.4g} {unit} "
                     f"({e['peak_joint']}) | {_pct(e['peak_relative']).strip()} % |")
    return lines


def _event_pages(data: dict[str, Any], unit: str) -> list[str]:
    pages = data.get("report", {}).get("event_pages", {})
    if not data["events"]:
        return []
    lines = ["", "## Events", ""]
    missing = [i for i in range(1, len(data["events"]) + 1) if str(i) not in pages]
    if missing:
        lines += [f"Event pages for the {len(pages)} events with the largest peak excess "
                  f"relative to the width; events without one: "
                  f"{', '.join(map(str, missing[:50]))}{' ...' if len(missing) > 50 else ''}.",
                  ""]
    t0 = _t0(data)
    for i, e in enumerate(data["events"], 1):
        if str(i) not in pages:
            continue
        peaks = "; ".join(f"{p['joint']} {p['excess']:.4g} {unit} {p['side']} the band "
                          f"at {p['t'] - t0:.3f} s ({_pct(p['relative']).strip()} % of its "
                          "width)" for p in e["peaks"])
        lines += [f"### Event {i}: {e['t_start'] - t0:.3f}-{e['t_end'] - t0:.3f} s", "",
                  f"{e['samples_outside']} samples outside; {peaks}.", "",
                  f"![event {i}]({pages[str(i)]})", ""]
    return lines


def _t0(data: dict[str, Any]) -> float:
    """Epoch time stamps (ROS bags) are shown from the first sample."""
    t0 = data.get("t_first") or 0.0
    return float(t0) if abs(t0) > 1e5 else 0.0


def write_markdown(path: Path, data: dict[str, Any], figures: list[str]) -> None:
    unit = "A" if data["signal"]["unit"] == "current" else "N·m"
    lines = [f"# iacli detect: `{shown_path(data['log'])}`", ""]
    ev = data["events"]
    lines.append(f"**{'COLLISION' if ev else 'no collision'}**: {len(ev)} event(s) in "
                 f"{data['duration_s']:.3f} s, {data['samples']['processed']} samples "
                 f"(method `{data['method']}`, {_form_text(data)}, "
                 f"filter {_filter_text(data['filter'])}).")
    lines.append("")
    if _t0(data):
        lines += [f"Times from the first sample, t0 = {_t0(data):.6f} s (log time).", ""]
    if ev:
        lines += [*_event_rows(data, unit), ""]
    s = data["samples"]
    lines += ["## Input", "",
              f"- samples read {s['read']}, processed {s['processed']}; skipped: "
              + (", ".join(f"{k} {v}" for k, v in s["skipped"].items()) or "none"),
              f"- truncated: {'yes, ' + str(s['lost']) + ' lost' if s['truncated'] else 'no'}",
              f"- gaps: {len(data['gaps'])}, interruptions (filter restarted): "
              f"{len(data['interruptions'])}",
              f"- topics: {_topics_text(data['topics'])}; time source: "
              f"{data['time_source']}"]
    if data["filter"].get("sample_rate_hz"):
        lines.append(f"- sample rate {data['filter']['sample_rate_hz']:.6g} Hz")
    for w in data["warnings"]:
        lines.append(f"- warning: {w}")
    res = data.get("residual", {})
    lines += ["", "## Envelope width and residual (filtered)", "",
              "| joint | width mean | width min | residual rms | residual max abs |",
              "|---|---|---|---|---|"]
    for j, w in data["envelope_width"]["mean"].items():
        rr = (f"{res['rms'][j]:.4g} {unit} | {res['max_abs'][j]:.4g} {unit}" if res
              else "- | -")
        lines.append(f"| {j} | {w:.4g} {unit} | {data['envelope_width']['min'][j]:.4g} "
                     f"{unit} | {rr} |")
    lines += ["", "The residual is the filtered signal minus the filtered nominal model; "
              "an event is a residual outside the guaranteed band (lower plot of each "
              "figure).", *_event_pages(data, unit), "", "## Signal against thresholds", ""]
    lines += [f"![{f}]({f})" for f in figures]
    lines += ["", *_files_md(data), "## Inputs", ""]
    for name, info in data["inputs"].items():
        lines.append(f"- {name}: `{shown_path(info['path'])}` sha256 `{info['sha256']}`")
    with atomic_open(path) as fh:
        fh.write("\n".join(lines) + "\n")


def _files_md(data: dict[str, Any]) -> list[str]:
    rep = data.get("report")
    if not rep:
        return []
    if rep["level"] == "summary":
        what = "are not written (report level `summary`)"
    else:
        kept = ("every sample" if rep["level"] == "full" and (rep["decimate"] or 1) <= 1 else
                f"every sample of the event windows and 1 in {rep['decimate']} elsewhere"
                if rep["level"] == "full" else "the event windows only")
        what = (f"hold {kept} (report level `{rep['level']}`: {rep['samples_written']} of "
                f"{data['samples']['processed']} samples)")
    lines = ["## Files", "",
             f"- envelope.csv and report.mcap {what}; event windows: {rep['pad_s']:g} s "
             f"around the outside samples, {rep['samples_in_event_windows']} samples"]
    if rep["level"] != "summary":
        lines.append("- report.mcap opens in Foxglove with `foxglove-layout.json` "
                     "(plots by joint name: `/iacli/envelope.joints.<joint>.residual`)")
    return [*lines, ""]


class _Counter:
    """A block sink counting samples."""

    def __init__(self) -> None:
        self.samples = 0

    def push(self, b: DetectedBlock) -> None:
        self.samples += len(b.t)


class DetectReport:
    """The files of one log's report under ``out``; :attr:`sinks` are fed while the log
    streams; :meth:`write` then completes them and writes the figures, report.json and
    report.md; :meth:`abort` removes the partial files of a failed run.

    ``level`` (:data:`REPORT_LEVELS`) and ``decimate`` choose what envelope.csv and
    report.mcap hold; the samples within ``pad`` s of an outside sample are always there
    at full rate (except at ``summary``, which writes neither file), and so are the pauses
    shorter than ``merge_gap`` between them (one event, one window). ``event_pages``: the
    most events with a page (a zoomed figure): those in the windows with the largest
    excess relative to the width. Files of an earlier report in ``out`` that this one does
    not replace (its event pages, and at ``summary`` envelope.csv / report.mcap) are
    removed once this one is complete."""

    def __init__(self, out: Path, joints: tuple[str, ...], unit: str, *, level: str = "full",
                 decimate: int = 1, pad: float = 0.5, event_pages: int = 16,
                 urdf: Path | None = None, merge_gap: float = 0.0) -> None:
        if level not in REPORT_LEVELS:
            raise ValueError(f"report level {level!r}: not one of {REPORT_LEVELS}")
        if decimate < 1:
            raise ValueError(f"decimate must be >= 1, got {decimate}")
        self._made_dir = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        self.out = out
        self.joints = joints
        self.unit = unit
        self.level, self.decimate, self.pad, self.urdf = level, decimate, pad, urdf
        self.csv = EnvelopeCsv(out / "envelope.csv", joints, unit) if level != "summary" else None
        self.mcap = McapReport(out / "report.mcap", joints, unit) if level != "summary" else None
        files: list[BlockSink] = [f for f in (self.csv, self.mcap) if f is not None]
        self.plots = PlotBuffer(len(joints))
        self.resid = ResidualBuffer(len(joints))
        self.pages = EventPages(len(joints), pad, keep=event_pages)
        self.windows = EventWindows([self.pages, *files] if level == "events" else
                                    [self.pages], pad, every=0, bridge=merge_gap)
        self.thinned = (EventWindows(files, pad, every=decimate, bridge=merge_gap)
                        if level == "full" and decimate > 1 else None)
        direct = files if level == "full" and decimate == 1 else []
        self._counter = _Counter() if direct else None
        self._sinks: tuple[BlockSink, ...] = (
            *direct, *(s for s in (self.thinned, self._counter) if s is not None),
            self.windows, self.plots, self.resid)

    @property
    def sinks(self) -> tuple[BlockSink, ...]:
        return self._sinks

    def abort(self) -> None:
        for f in (self.csv, self.mcap):
            if f is not None:
                f.f.abort()
        if self._made_dir:
            with contextlib.suppress(OSError):
                self.out.rmdir()          # only if empty: this run made it

    def _written(self) -> int:
        if self.level == "summary":
            return 0
        if self._counter is not None:
            return self._counter.samples
        src = self.thinned if self.thinned is not None else self.windows
        return src.kept

    def write(self, result: DetectionResult, data: dict[str, Any]) -> dict[str, Any]:
        """Complete the files for ``result`` (``data``: :func:`result_dict`); returns the
        content of report.json (``data`` with ``residual`` and ``report``)."""
        for w in (self.thinned, self.windows):
            if w is not None:
                w.close()
        if self.csv is not None:
            self.csv.close()
        if self.mcap is not None:
            self.mcap.close(result)
            layout = foxglove_layout(self.joints, result.unit_label, self.urdf)
            write_json(self.out / "foxglove-layout.json", layout)
        figures = []
        for k, joint in enumerate(self.joints):
            name = f"{joint}.png"
            joint_figure(self.out / name, self.plots, result, k, self.resid)
            figures.append(name)
        pages = self._pages(result)
        data = {**data, "residual": self.resid.summary(self.joints),
                "report": {"level": self.level,
                           "decimate": self.decimate if self.level == "full" else None,
                           "pad_s": self.pad, "samples_written": self._written(),
                           "samples_in_event_windows": self.windows.in_windows,
                           "event_pages": pages}}
        stale = self._stale(set(pages.values()))
        write_json(self.out / "report.json", data)
        write_markdown(self.out / "report.md", data, figures)
        for f in stale:
            f.unlink(missing_ok=True)
        return data

    def _pages(self, result: DetectionResult) -> dict[str, str]:
        """Draw the event pages: at most ``event_pages``, the events of the windows with
        the largest excess relative to the width first; event number -> file name."""
        ranked = [(-r, i, e) for i, e in enumerate(result.events, 1)
                  if (r := self.pages.rank(e)) is not None]
        pages = {}
        for _, i, e in sorted(ranked, key=lambda x: (x[0], x[1]))[:self.pages.keep]:
            name = f"event-{i:03d}.png"
            if self.pages.figure(self.out / name, result, e):
                pages[i] = name
        return {str(i): pages[i] for i in sorted(pages)}

    def _stale(self, keep: set[str]) -> list[Path]:
        """Files of the earlier report in ``out`` that this one does not replace: the event
        pages its report.json lists (only names iacli gives them), and at ``summary``
        envelope.csv, report.mcap and foxglove-layout.json."""
        old: list[Path] = []
        try:
            prev = json.loads((self.out / "report.json").read_text(encoding="utf-8"))
            names = prev.get("report", {}).get("event_pages", {}).values()
        except (OSError, ValueError, AttributeError):
            names = []
        old += [self.out / n for n in names
                if isinstance(n, str) and _PAGE.fullmatch(n) and n not in keep]
        if self.level == "summary":
            old += [self.out / n for n in ("envelope.csv", "report.mcap",
                                           "foxglove-layout.json")]
        return [f for f in old if f.is_file()]


def _form_text(data: dict[str, Any]) -> str:
    """How the envelope was formed, for the summary lines."""
    if data.get("form") == "momentum":
        return "momentum form, no acceleration"
    return f"acceleration from {data['acceleration_source']}"


def _pct(rel: float | None) -> str:
    """A width ratio as a percentage, 7 characters (huge where the width is ~0)."""
    if rel is None:
        return "    inf"
    return f"{100 * rel:>7.1f}" if rel < 100 else f"{100 * rel:>7.2g}"


def events_table(data: dict[str, Any]) -> str:
    """Human-readable summary of one log's report (stdout of ``iacli detect``)."""
    unit = "A" if data["signal"]["unit"] == "current" else "N·m"
    ev = data["events"]
    s = data["samples"]
    t0 = data.get("t_first") or 0.0
    rel = abs(t0) > 1e5      # epoch stamps: show times from the first sample
    head = (f"{data['log']}: {'COLLISION' if ev else 'no collision'}, {len(ev)} event(s); "
            f"{s['processed']} samples in {data['duration_s']:.3f} s ({data['method']}, "
            f"{_form_text(data)})")
    lines = [head]
    if rel and ev:
        lines.append(f"  times from the first sample, t0 = {t0:.6f} s")
    skipped = sum(s["skipped"].values())
    if skipped or s["truncated"] or data["gaps"]:
        why = f" ({', '.join(f'{k}: {v}' for k, v in s['skipped'].items())})" if skipped else ""
        lost = f", {s['lost']} lost" if s["truncated"] and s["lost"] else ""
        lines.append(f"  skipped {skipped}{why}, gaps {len(data['gaps'])}, "
                     f"truncated {'yes' + lost if s['truncated'] else 'no'}")
    if ev:
        lines.append(f"  {'#':>3} {'start [s]':>10} {'end [s]':>10}  {'peak':>10} "
                     f"{'of width':>8}  {'at':<14} joints")
        for i, e in enumerate(ev, 1):
            ts, te = (e["t_start"] - t0, e["t_end"] - t0) if rel else (e["t_start"], e["t_end"])
            lines.append(f"  {i:>3} {ts:>10.3f} {te:>10.3f}  "
                         f"{e['peak_excess']:>8.4g} {unit:<4}{_pct(e['peak_relative'])} %  "
                         f"{e['peak_joint']:<14} {', '.join(e['joints'])}")
    return "\n".join(lines)
