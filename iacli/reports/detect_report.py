"""Reports of ``iacli detect``: report.json, envelope.csv, report.md + PNGs, report.mcap.

The per-sample outputs (envelope.csv, report.mcap, the plot buffers) are block sinks fed
while the log streams (:class:`~iacli.detection.detector.BlockSink`), so memory stays flat;
each file is written under a temporary name and renamed when complete (atomic).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli import __version__
from iacli.detection.results import DetectedBlock, DetectionResult
from iacli.io.atomic import AtomicFile, atomic_open
from iacli.io.hashing import sha256_path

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


class PlotBuffer:
    """Min/max decimation of signal and bounds for the figures (bounded memory): at most
    ``2 * bins`` points per series, merged pairwise when full."""

    def __init__(self, n: int, bins: int = 3000) -> None:
        self.bins = bins
        self.n = n
        self.t: list[FloatArray] = []
        self.size = 1          # samples per bin
        self._rows: list[FloatArray] = []   # each (k, 1 + 6n): t, min/max of sig, lo, hi
        self._pending: FloatArray | None = None

    def push(self, b: DetectedBlock) -> None:
        data = np.concatenate([b.t[:, None], b.signal, b.lower, b.upper], axis=1)
        if self._pending is not None:
            data = np.concatenate([self._pending, data])
            self._pending = None
        full = (len(data) // self.size) * self.size
        if full < len(data):
            self._pending = data[full:]
            data = data[:full]
        if len(data):
            self._rows.append(self._reduce(data, self.size))
        total = sum(len(r) for r in self._rows)
        if total > 2 * self.bins:
            merged = np.concatenate(self._rows)
            if len(merged) % 2:
                merged, tail = merged[:-1], merged[-1:]
            else:
                tail = merged[:0]
            mn = np.minimum(merged[0::2], merged[1::2])
            mx = np.maximum(merged[0::2], merged[1::2])
            out = np.concatenate([merged[0::2, :1], mn[:, 1:1 + 3 * self.n],
                                  mx[:, 1 + 3 * self.n:]], axis=1)
            self._rows = [out, tail] if len(tail) else [out]
            self.size *= 2

    def _reduce(self, data: FloatArray, size: int) -> FloatArray:
        n3 = 3 * self.n
        if size == 1:
            return np.concatenate([data[:, :1], data[:, 1:], data[:, 1:]], axis=1)
        d = data.reshape(-1, size, data.shape[1])
        return np.concatenate([d[:, 0, :1], d[:, :, 1:1 + n3].min(axis=1),
                               d[:, :, 1:1 + n3].max(axis=1)], axis=1)

    def series(self) -> FloatArray:
        """(k, 1 + 6n): t, then min of (signal, lower, upper), then max of the same."""
        rows = list(self._rows)
        if self._pending is not None and len(self._pending):
            rows.append(self._reduce(self._pending, 1))
        return np.concatenate(rows) if rows else np.zeros((0, 1 + 6 * self.n))


class McapReport:
    """``report.mcap``: channel ``/iacli/envelope`` (JSON per sample: t, signal, lower, upper,
    residual arrays in configured joint order) and ``/iacli/events`` (foxglove.Log)."""

    def __init__(self, path: Path, joints: tuple[str, ...], unit: str) -> None:
        from mcap.writer import Writer

        self.f = AtomicFile(path, "wb")
        self.w = Writer(self.f.fh)
        self.w.start(profile="", library=f"iacli {__version__}")
        arr = {"type": "array", "items": {"type": "number"}}
        env_schema = self.w.register_schema(
            name="iacli.Envelope", encoding="jsonschema",
            data=json.dumps({"type": "object", "title": f"iacli envelope ({unit})",
                             "properties": {"t": {"type": "number"},
                                            "joints": {"type": "array",
                                                       "items": {"type": "string"}},
                                            "signal": arr, "lower": arr, "upper": arr,
                                            "residual": arr, "outside": arr}}).encode())
        log_schema = self.w.register_schema(
            name="foxglove.Log", encoding="jsonschema", data=json.dumps(_FOXGLOVE_LOG).encode())
        self.env_ch = self.w.register_channel("/iacli/envelope", "json", env_schema)
        self.log_ch = self.w.register_channel("/iacli/events", "json", log_schema)
        self.joints = list(joints)
        self.seq = 0

    def push(self, b: DetectedBlock) -> None:
        res = b.residual
        out = (b.excess > 0).astype(int)
        for k in range(len(b.t)):
            ns = round(float(b.t[k]) * 1e9)
            msg = {"t": float(b.t[k]), "joints": self.joints,
                   "signal": b.signal[k].tolist(), "lower": b.lower[k].tolist(),
                   "upper": b.upper[k].tolist(), "residual": res[k].tolist(),
                   "outside": out[k].tolist()}
            self.w.add_message(self.env_ch, log_time=max(ns, 0), publish_time=max(ns, 0),
                               data=json.dumps(msg).encode(), sequence=self.seq)
            self.seq += 1

    def close(self, result: DetectionResult) -> None:
        for e in result.events:
            ns = max(0, round(e.t_start * 1e9))
            peaks = ", ".join(f"{p.joint} {p.excess:.3g} {result.unit_label} "
                              f"({100 * p.relative:.0f} % of width)" for p in e.peaks.values())
            msg = {"timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9}, "level": 4,
                   "message": f"collision {e.t_start:.3f}-{e.t_end:.3f} s: {peaks}",
                   "name": "iacli.detect", "file": result.path, "line": 0}
            self.w.add_message(self.log_ch, log_time=ns, publish_time=ns,
                               data=json.dumps(msg).encode())
        self.w.finish()  # type: ignore[no-untyped-call]
        self.f.commit()


_FOXGLOVE_LOG = {
    "title": "foxglove.Log", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                        "nsec": {"type": "integer"}}},
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error"},
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer"},
    },
}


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


class ResidualBuffer(PlotBuffer):
    """A :class:`PlotBuffer` of the residual: filtered signal and bounds minus the
    filtered nominal model ``c0`` (the band centred on the model, paper Fig. 10); it also
    keeps per joint the residual's sum of squares and largest magnitude (signal unit)."""

    def __init__(self, n: int, bins: int = 3000) -> None:
        super().__init__(n, bins)
        self.count = 0
        self.sumsq = np.zeros(n)
        self.max_abs = np.zeros(n)

    def push(self, b: DetectedBlock) -> None:
        res = b.signal - b.c0
        self.count += len(b.t)
        self.sumsq += np.square(res).sum(axis=0)
        if len(b.t):
            self.max_abs = np.maximum(self.max_abs, np.abs(res).max(axis=0))
        super().push(DetectedBlock(b.t, b.index, res, b.lower - b.c0, b.upper - b.c0, b.c0,
                                   b.excess))

    def summary(self, joints: tuple[str, ...]) -> dict[str, dict[str, float]]:
        """``rms`` and ``max_abs`` of the residual per joint (signal unit)."""
        rms = np.sqrt(self.sumsq / max(1, self.count))
        return {"rms": dict(zip(joints, rms.tolist(), strict=True)),
                "max_abs": dict(zip(joints, self.max_abs.tolist(), strict=True))}


def _band_axes(ax: Any, buf: PlotBuffer, k: int, band: str, line: str) -> None:
    """Signal (black) and its band (blue) of joint ``k`` from a buffer's min/max series."""
    s = buf.series()
    n = buf.n
    t = s[:, 0]
    mn, mx = s[:, 1:1 + 3 * n], s[:, 1 + 3 * n:]
    ax.fill_between(t, mn[:, n + k], mx[:, 2 * n + k], color="tab:blue", alpha=0.25, lw=0,
                    label=band)
    ax.plot(t, mn[:, n + k], color="tab:blue", lw=0.6)
    ax.plot(t, mx[:, 2 * n + k], color="tab:blue", lw=0.6)
    ax.fill_between(t, mn[:, k], mx[:, k], color="k", alpha=0.8, lw=0.6, label=line)


def event_figure(path: Path, buf: PlotBuffer, result: DetectionResult, k: int,
                 resid: PlotBuffer | None = None) -> None:
    """One joint: filtered signal against its filtered thresholds (the paper's Fig. 10
    idea) and, with ``resid`` (a :class:`ResidualBuffer`), below it the residual against
    the guaranteed band centred on the nominal model; events shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = 1 if resid is None else 2
    fig, axes = plt.subplots(rows, 1, figsize=(9.0, 2.8 * rows), sharex=True, squeeze=False)
    _band_axes(axes[0, 0], buf, k, "filtered envelope", "filtered signal")
    if resid is not None:
        ax = axes[1, 0]
        _band_axes(ax, resid, k, "guaranteed band - nominal model",
                   "residual (filtered signal - filtered nominal model)")
        ax.axhline(0.0, color="0.5", lw=0.5)
    for ax in axes[:, 0]:
        for e in result.events:
            if result.joints[k] in e.peaks:
                ax.axvspan(e.t_start, max(e.t_end, e.t_start + 1e-3), color="tab:red",
                           alpha=0.3)
        ax.set_ylabel(result.unit_label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="upper right")
    axes[0, 0].set_title(result.joints[k], fontsize=9)
    axes[-1, 0].set_xlabel("time [s]", fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def write_markdown(path: Path, data: dict[str, Any], figures: list[str]) -> None:
    unit = "A" if data["signal"]["unit"] == "current" else "N·m"
    lines = [f"# iacli detect: `{data['log']}`", ""]
    ev = data["events"]
    lines.append(f"**{'COLLISION' if ev else 'no collision'}**: {len(ev)} event(s) in "
                 f"{data['duration_s']:.3f} s, {data['samples']['processed']} samples "
                 f"(method `{data['method']}`, {_form_text(data)}, "
                 f"filter `{data['filter'].get('kind')}`).")
    lines.append("")
    if ev:
        lines += ["| # | start [s] | end [s] | joints | peak excess (joint) | of its width |",
                  "|---|---|---|---|---|---|"]
        for i, e in enumerate(ev, 1):
            lines.append(f"| {i} | {e['t_start']:.3f} | {e['t_end']:.3f} | "
                         f"{', '.join(e['joints'])} | {e['peak_excess']:.4g} {unit} "
                         f"({e['peak_joint']}) | {_pct(e['peak_relative']).strip()} % |")
        lines.append("")
    s = data["samples"]
    lines += ["## Input", "",
              f"- samples read {s['read']}, processed {s['processed']}; skipped: "
              + (", ".join(f"{k} {v}" for k, v in s["skipped"].items()) or "none"),
              f"- truncated: {'yes, ' + str(s['lost']) + ' lost' if s['truncated'] else 'no'}",
              f"- gaps: {len(data['gaps'])}, interruptions (filter restarted): "
              f"{len(data['interruptions'])}",
              f"- topics: {data['topics'] or '-'}; time source: {data['time_source']}"]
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
              "figure).", "", "## Signal against thresholds", ""]
    lines += [f"![{f}]({f})" for f in figures]
    lines += ["", "## Inputs", ""]
    for name, info in data["inputs"].items():
        lines.append(f"- {name}: `{info['path']}` sha256 `{info['sha256']}`")
    with atomic_open(path) as fh:
        fh.write("\n".join(lines) + "\n")


class DetectReport:
    """The files of one log's report under ``out``: envelope.csv, report.mcap and the plot
    buffer are block sinks (:attr:`sinks`) fed while the log streams; :meth:`write` then
    completes them and writes the figures, report.json and report.md; :meth:`abort`
    removes the partial files of a failed run."""

    def __init__(self, out: Path, joints: tuple[str, ...], unit: str) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.out = out
        self.joints = joints
        self.csv = EnvelopeCsv(out / "envelope.csv", joints, unit)
        self.mcap = McapReport(out / "report.mcap", joints, unit)
        self.plots = PlotBuffer(len(joints))
        self.resid = ResidualBuffer(len(joints))

    @property
    def sinks(self) -> tuple[EnvelopeCsv, McapReport, PlotBuffer, ResidualBuffer]:
        return self.csv, self.mcap, self.plots, self.resid

    def abort(self) -> None:
        for f in (self.csv, self.mcap):
            f.f.abort()

    def write(self, result: DetectionResult, data: dict[str, Any]) -> None:
        """Complete the files for ``result`` (whose report.json content is ``data``)."""
        self.csv.close()
        self.mcap.close(result)
        figures = []
        for k, joint in enumerate(self.joints):
            name = f"{joint}.png"
            event_figure(self.out / name, self.plots, result, k, self.resid)
            figures.append(name)
        data = {**data, "residual": self.resid.summary(self.joints)}
        write_json(self.out / "report.json", data)
        write_markdown(self.out / "report.md", data, figures)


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
