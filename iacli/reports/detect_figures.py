"""Figures of ``iacli detect``: one overview per joint and one page per event.

Both are fed while the log streams (block sinks) and keep bounded memory: a
:class:`PlotBuffer` min/max-decimates its series to at most ``2 * bins`` points, and
:class:`EventPages` keeps the full-rate samples of at most ``keep`` event windows.
Arrays: (T, n) in configured joint order, signal unit; times in s (log time).
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli.detection.events import Event
from iacli.detection.results import DetectedBlock, DetectionResult

FloatArray = NDArray[np.float64]


class PlotBuffer:
    """Min/max decimation of per-joint series for the figures (bounded memory): at most
    ``2 * bins`` points per series, merged pairwise when full. The series
    (:attr:`SERIES`) are the filtered signal, lower and upper bounds and nominal model."""

    SERIES: tuple[str, ...] = ("signal", "lower", "upper", "nominal")

    def __init__(self, n: int, bins: int = 3000) -> None:
        self.bins = bins
        self.n = n
        self.size = 1          # samples per bin
        self._rows: list[FloatArray] = []   # each (k, 1 + 2 m n): t, min of series, max
        self._pending: FloatArray | None = None

    def columns(self, b: DetectedBlock) -> list[FloatArray]:
        """The (T, n) arrays of :attr:`SERIES` for one block."""
        return [b.signal, b.lower, b.upper, b.c0]

    @property
    def width(self) -> int:
        return len(self.SERIES) * self.n

    def push(self, b: DetectedBlock) -> None:
        data = np.concatenate([b.t[:, None], *self.columns(b)], axis=1)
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
            w = self.width
            merged = np.concatenate(self._rows)
            if len(merged) % 2:
                merged, tail = merged[:-1], merged[-1:]
            else:
                tail = merged[:0]
            mn = np.minimum(merged[0::2], merged[1::2])
            mx = np.maximum(merged[0::2], merged[1::2])
            out = np.concatenate([merged[0::2, :1], mn[:, 1:1 + w], mx[:, 1 + w:]], axis=1)
            self._rows = [out, tail] if len(tail) else [out]
            self.size *= 2

    def _reduce(self, data: FloatArray, size: int) -> FloatArray:
        w = self.width
        if size == 1:
            return np.concatenate([data[:, :1], data[:, 1:], data[:, 1:]], axis=1)
        d = data.reshape(-1, size, data.shape[1])
        return np.concatenate([d[:, 0, :1], d[:, :, 1:1 + w].min(axis=1),
                               d[:, :, 1:1 + w].max(axis=1)], axis=1)

    def series(self) -> FloatArray:
        """(k, 1 + 2 m n): t, then the min of each series (series-major, then joint),
        then the max of the same."""
        rows = list(self._rows)
        if self._pending is not None and len(self._pending):
            rows.append(self._reduce(self._pending, 1))
        return np.concatenate(rows) if rows else np.zeros((0, 1 + 2 * self.width))

    def joint(self, k: int) -> tuple[FloatArray, dict[str, tuple[FloatArray, FloatArray]]]:
        """Joint ``k``: the bin times and per series name its (min, max) per bin."""
        s = self.series()
        n, w = self.n, self.width
        out = {name: (s[:, 1 + i * n + k], s[:, 1 + w + i * n + k])
               for i, name in enumerate(self.SERIES)}
        return s[:, 0], out


class ResidualBuffer(PlotBuffer):
    """A :class:`PlotBuffer` of the residual: the filtered signal and bounds minus the
    filtered nominal model ``c0`` (the band centred on the model, paper Fig. 10); it also
    keeps per joint the residual's sum of squares and largest magnitude (signal unit)."""

    SERIES = ("signal", "lower", "upper")

    def __init__(self, n: int, bins: int = 3000) -> None:
        super().__init__(n, bins)
        self.count = 0
        self.sumsq = np.zeros(n)
        self.max_abs = np.zeros(n)

    def columns(self, b: DetectedBlock) -> list[FloatArray]:
        return [b.signal - b.c0, b.lower - b.c0, b.upper - b.c0]

    def push(self, b: DetectedBlock) -> None:
        res = b.signal - b.c0
        self.count += len(b.t)
        self.sumsq += np.square(res).sum(axis=0)
        if len(b.t):
            self.max_abs = np.maximum(self.max_abs, np.abs(res).max(axis=0))
        super().push(b)

    def summary(self, joints: tuple[str, ...]) -> dict[str, dict[str, float]]:
        """``rms`` and ``max_abs`` of the residual per joint (signal unit)."""
        rms = np.sqrt(self.sumsq / max(1, self.count))
        return {"rms": dict(zip(joints, rms.tolist(), strict=True)),
                "max_abs": dict(zip(joints, self.max_abs.tolist(), strict=True))}


def _time_offset(result: DetectionResult) -> float:
    """Epoch time stamps (ROS bags) are plotted from the first sample."""
    t0 = result.t_first or 0.0
    return t0 if abs(t0) > 1e5 else 0.0


def _band_axes(ax: Any, buf: PlotBuffer, k: int, t0: float, residual: bool,
               labels: bool = True) -> None:
    """Joint ``k`` of ``buf``: the band (blue), the nominal model (green; absolute only)
    and the signal (black), each drawn from its per-bin min and max (``labels``: name them
    in the legend)."""
    t, s = buf.joint(k)
    t = t - t0
    band = "guaranteed band - nominal model" if residual else "filtered envelope"
    line = ("residual (filtered signal - filtered nominal model)" if residual
            else "filtered signal")
    if not labels:
        band = line = "_nolegend_"
    lo, hi = s["lower"][0], s["upper"][1]
    ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.25, lw=0, label=band)
    ax.plot(t, lo, color="tab:blue", lw=0.6)
    ax.plot(t, hi, color="tab:blue", lw=0.6)
    if "nominal" in s:
        mn, mx = s["nominal"]
        ax.fill_between(t, mn, mx, color="tab:green", alpha=0.9, lw=0.6,
                        label="filtered nominal model" if labels else "_nolegend_")
    else:
        ax.axhline(0.0, color="tab:green", lw=0.6)
    ax.fill_between(t, *s["signal"], color="k", alpha=0.8, lw=0.6, label=line)


def _save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    # fixed margins (in inches): tight_layout drew every figure twice (a third of the time)
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.75 / w, right=1 - 0.15 / w, bottom=0.5 / h, top=1 - 0.35 / h,
                        hspace=0.3, wspace=0.2)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def joint_figure(path: Path, buf: PlotBuffer, result: DetectionResult, k: int,
                 resid: PlotBuffer | None = None) -> None:
    """One joint over the whole log: filtered signal, its filtered envelope and the
    filtered nominal model (the paper's Fig. 10 idea) and, with ``resid`` (a
    :class:`ResidualBuffer`), below it the residual against the guaranteed band centred on
    the nominal model; events on this joint shaded."""
    plt = _pyplot()
    rows = 1 if resid is None else 2
    fig, axes = plt.subplots(rows, 1, figsize=(9.0, 2.8 * rows), sharex=True, squeeze=False)
    t0 = _time_offset(result)
    _band_axes(axes[0, 0], buf, k, t0, residual=False)
    if resid is not None:
        _band_axes(axes[1, 0], resid, k, t0, residual=True)
    for ax in axes[:, 0]:
        for e in result.events:
            if result.joints[k] in e.peaks:
                ax.axvspan(e.t_start - t0, max(e.t_end, e.t_start + 1e-3) - t0,
                           color="tab:red", alpha=0.3)
        ax.set_ylabel(result.unit_label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="upper right")
    axes[0, 0].set_title(result.joints[k], fontsize=9)
    axes[-1, 0].set_xlabel("time from the first sample [s]" if t0 else "time [s]",
                           fontsize=8)
    _save(fig, path)


@dataclass
class _Window:
    """The full-rate samples of one event window (a run of kept samples)."""

    t_first: float
    t_last: float
    absolute: PlotBuffer
    residual: ResidualBuffer
    peak: float = 0.0          # largest excess relative to the width in the window
    order: int = 0

    def __lt__(self, other: _Window) -> bool:      # heap order: smallest peak first
        return (self.peak, -self.order) < (other.peak, -other.order)


@dataclass
class EventPages:
    """A block sink behind :class:`~iacli.reports.windows.EventWindows` (``every=0``): it
    receives the samples within ``pad`` s of an outside sample and keeps them per window
    (a new window starts after a pause longer than ``pad``), at full rate up to ``2 *
    bins`` samples per window (min/max-decimated beyond). Of the closed windows it keeps
    the ``keep`` with the largest peak excess relative to the envelope width."""

    n: int
    pad: float = 0.5
    keep: int = 16
    bins: int = 2500
    _heap: list[_Window] = field(default_factory=list)
    _open: _Window | None = None
    _count: int = 0

    def push(self, b: DetectedBlock) -> None:
        t = b.t
        prev = np.concatenate([[self._open.t_last if self._open else -np.inf], t[:-1]])
        cuts = [0, *np.flatnonzero(t - prev > self.pad).tolist(), len(t)]
        for a, c in itertools.pairwise(cuts):
            if c <= a:
                continue
            if a > 0 or self._open is None or t[0] - self._open.t_last > self.pad:
                self._close()
                self._count += 1
                self._open = _Window(float(t[a]), float(t[a]), PlotBuffer(self.n, self.bins),
                                     ResidualBuffer(self.n, self.bins), order=self._count)
            w = self._open
            assert w is not None
            part = b.take(slice(a, c))
            w.absolute.push(part)
            w.residual.push(part)
            w.t_last = float(t[c - 1])
            width = part.upper - part.lower
            rel = np.divide(part.excess, width, out=np.full_like(width, np.inf),
                            where=width > 0)
            rel[part.excess <= 0] = 0.0
            w.peak = max(w.peak, float(rel.max()))

    def _close(self) -> None:
        if self._open is None:
            return
        heapq.heappush(self._heap, self._open)
        if len(self._heap) > self.keep:
            heapq.heappop(self._heap)
        self._open = None

    def windows(self) -> list[_Window]:
        """The kept windows in time order (the open one closed first)."""
        self._close()
        return sorted(self._heap, key=lambda w: w.t_first)

    def rank(self, event: Event) -> float | None:
        """The largest excess relative to the width in the kept window that holds
        ``event``'s first outside sample (``None``: not kept)."""
        wins = [w.peak for w in self.windows() if w.t_first <= event.t_start <= w.t_last]
        return max(wins) if wins else None

    def figure(self, path: Path, result: DetectionResult, event: Event) -> bool:
        """The page figure of ``event``: per joint involved, its signal, envelope and
        nominal model (left) and residual against the guaranteed band (right), ``pad`` s
        around the event, the event shaded. False if no window of it was kept."""
        lo, hi = event.t_start - self.pad, event.t_end + self.pad
        wins = [w for w in self.windows() if w.t_last >= lo and w.t_first <= hi]
        if not any(w.t_first <= event.t_start <= w.t_last for w in wins):
            return False
        plt = _pyplot()
        joints = [j for j in result.joints if j in event.peaks]
        fig, axes = plt.subplots(len(joints), 2, figsize=(11.0, 2.3 * len(joints) + 0.4),
                                 sharex=True, squeeze=False)
        t0 = _time_offset(result)
        for r, name in enumerate(joints):
            k = result.joints.index(name)
            for c, res in enumerate((False, True)):
                ax = axes[r, c]
                for i, win in enumerate(wins):
                    _band_axes(ax, win.residual if res else win.absolute, k, t0,
                               residual=res, labels=i == 0)
                ax.axvspan(event.t_start - t0, max(event.t_end, event.t_start + 1e-3) - t0,
                           color="tab:red", alpha=0.25)
                ax.set_xlim(lo - t0, hi - t0)
                ax.set_title(f"{name}: {'residual' if res else 'absolute'}", fontsize=9)
                ax.set_ylabel(result.unit_label, fontsize=8)
                ax.tick_params(labelsize=7)
        for ax in axes[0]:
            ax.legend(fontsize=6, loc="upper right")
        for ax in axes[-1]:
            ax.set_xlabel("time from the first sample [s]" if t0 else "time [s]", fontsize=8)
        _save(fig, path)
        return True
