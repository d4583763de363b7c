"""Calibration samples: free-motion logs read exactly as ``iacli detect`` reads them.

Every log goes through the detector's input stage
(:meth:`~iacli.detection.detector.Detector.prepared`): the same time source, joins by
joint name, acceleration source, interruptions and skip reasons. The samples of all logs
are kept in memory (calibration logs are minutes, not hours): about
``8 * n * (10 * bodies + 8) * T`` bytes for the regressor of ``T`` samples.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from iacli.config import Config
from iacli.detection.detector import Detector, log_spec
from iacli.detection.filters import impulse_response
from iacli.detection.results import DetectionResult
from iacli.dynamics.model import RobotModel
from iacli.errors import LogError

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass
class LogSamples:
    """One calibration log: ``rows`` ``[start, stop)`` of :class:`CalibrationData`,
    ``segments`` (absolute rows) between interruptions, the filter taps ``h`` at its
    sample rate ``fs`` (Hz), and the input stage's counters (``result``)."""

    path: str
    result: DetectionResult
    start: int
    stop: int
    segments: list[tuple[int, int]]
    fs: float
    h: FloatArray

    @property
    def samples(self) -> int:
        return self.stop - self.start


@dataclass
class CalibrationData:
    """All samples of the calibration logs, configured joint order.

    ``t`` (T,) s (each log on its own clock); ``q``, ``qd``, ``qdd`` (T, n) rad, rad/s,
    rad/s^2 (``qdd`` the acceleration source, before ``acceleration_error``; zeros when
    read for the momentum form, which needs none); ``tau`` (T, n) the measured signal in
    N·m (a current log times ``motors.torque_per_amp``).
    """

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    tau: FloatArray
    logs: list[LogSamples] = field(default_factory=list)

    @property
    def size(self) -> int:
        return int(self.t.shape[0])

    @property
    def form(self) -> str:
        """The envelope form the logs were read for (``momentum`` or ``per_sample``)."""
        return self.logs[0].result.form if self.logs else "per_sample"

    def split(self) -> list[CalibrationData]:
        """One :class:`CalibrationData` per log, each with rows from 0 (the inverse of
        :func:`concat`)."""
        out = []
        for lg in self.logs:
            a, b = lg.start, lg.stop
            rel = replace(lg, start=0, stop=b - a,
                          segments=[(s - a, e - a) for s, e in lg.segments])
            out.append(CalibrationData(self.t[a:b], self.q[a:b], self.qd[a:b],
                                       self.qdd[a:b], self.tau[a:b], [rel]))
        return out

    def segments(self) -> list[tuple[int, int, FloatArray]]:
        """Every continuous segment as ``(start, stop, h)``."""
        return [(a, b, lg.h) for lg in self.logs for a, b in lg.segments]

    def drop(self, mask: NDArray[np.bool_]) -> CalibrationData:
        """Without the rows of ``mask`` (T,); the filter restarts after each dropped row,
        as the detector's does after a sample it cannot use."""
        keep = ~mask
        new_index = np.cumsum(keep) - 1          # old row -> new row (for kept rows)
        logs = []
        for lg in self.logs:
            cuts: list[int] = []
            for a, b in lg.segments:
                k = np.flatnonzero(keep[a:b]) + a
                if k.size == 0:
                    continue
                # a new segment starts at the first kept row and after every dropped one
                starts = k[np.concatenate([[True], np.diff(k) > 1])]
                cuts.extend(int(new_index[s]) for s in starts)
                cuts.append(int(new_index[k[-1]]) + 1)
            kept = np.flatnonzero(keep[lg.start:lg.stop])
            start = int(new_index[lg.start + kept[0]]) if kept.size else 0
            stop = start + kept.size
            segs = sorted(set(cuts) | {start, stop})
            logs.append(replace(lg, start=start, stop=stop,
                                segments=[(a, b) for a, b in itertools.pairwise(segs)
                                          if b > a]))
        return CalibrationData(self.t[keep], self.q[keep], self.qd[keep], self.qdd[keep],
                               self.tau[keep], [lg for lg in logs if lg.stop > lg.start])

    def noise_gain(self) -> FloatArray:
        """(T,) standard deviation of the filtered white noise at each row relative to the
        steady state: larger just after a filter restart (the held first sample)."""
        out = np.ones(self.size)
        for lg in self.logs:
            h = lg.h
            tail = np.cumsum(h[::-1])[::-1]                    # sum_{i >= k} h_i
            head = np.concatenate([[0.0], np.cumsum(h * h)])[:-1]   # sum_{i < k} h_i^2
            steady = float(h @ h)
            if steady <= 0:
                continue
            g = np.sqrt((head + tail * tail) / steady)
            for a, b in lg.segments:
                m = min(b - a, g.size)
                out[a:a + m] = np.maximum(g[:m], 1.0)
        return out


def torque_constant(cfg: Config) -> FloatArray | None:
    """(n,) N·m/A when the signal is a current (must be a point per joint), else None."""
    if cfg.detection.signal != "current":
        return None
    tpa = cfg.require_torque_per_amp("detection.signal: current")
    for j, iv in zip(cfg.joints, tpa, strict=True):
        if not iv.is_point:
            raise LogError(f"{cfg.path}: motors.torque_per_amp.{j}: iacli calibrate needs a "
                           f"single value (got {iv}); calibrate the torque constant first")
    return np.array([iv.lo for iv in tpa])


def concat(parts: list[CalibrationData]) -> CalibrationData:
    """The logs of ``parts`` one after the other (rows renumbered); every log must be read
    for the same envelope form (:func:`check_forms`)."""
    logs: list[LogSamples] = []
    row = 0
    for part in parts:
        for lg in part.logs:
            logs.append(replace(lg, start=lg.start + row, stop=lg.stop + row,
                                segments=[(a + row, b + row) for a, b in lg.segments]))
        row += part.size
    check_forms(logs)

    def cat(name: str) -> FloatArray:
        return np.concatenate([getattr(p, name) for p in parts])

    return CalibrationData(cat("t"), cat("q"), cat("qd"), cat("qdd"), cat("tau"), logs)


def check_forms(logs: list[LogSamples]) -> None:
    """:class:`~iacli.errors.LogError` unless every log resolved to the same form."""
    if len({lg.result.form for lg in logs}) > 1:
        raise LogError("the logs resolve to different envelope forms ("
                       + ", ".join(f"{lg.path}: {lg.result.form}" for lg in logs)
                       + "; momentum needs measured velocities): calibrate them separately "
                       "or give --form")


def collect_log(model: RobotModel, path: Path, form: str = "auto") -> CalibrationData:
    """One log read exactly as the detector in ``form`` would (``auto``: resolved as the
    detector does: momentum when the log carries measured velocities); raises
    :class:`~iacli.errors.LogError` for an unusable log. Several logs:
    :func:`iacli.calibration.tasks.read_logs`."""
    from iacli.logs import open_log

    det = Detector(model, "exact", jobs=1, form=form)
    cfg = det.cfg
    k = torque_constant(cfg)
    parts: dict[str, list[FloatArray]] = {f: [] for f in ("t", "q", "qd", "qdd", "tau")}
    reader = open_log(path, log_spec(cfg))
    res, blocks = det.prepared(reader)
    row = 0
    cuts: list[int] = []
    for b in blocks:
        cuts.extend((row + np.flatnonzero(b.restart)).tolist())
        parts["t"].append(b.t)
        parts["q"].append(b.q)
        parts["qd"].append(b.qd)
        parts["qdd"].append(b.qdd)
        parts["tau"].append(b.effort * k if k is not None else b.effort)
        row += b.t.size
    if row == 0:
        why = (": the momentum rows need measured velocities (--form per_sample "
               "differentiates positions)" if res.form == "momentum"
               and res.skipped.get("non-finite position or velocity") else "")
        raise LogError(f"{reader.report.path}: no usable samples (read "
                       f"{reader.report.samples}){why}")
    fs = float(res.filter.get("sample_rate_hz", 0.0))   # the detector's own rate
    if not fs > 0:
        raise LogError(f"{reader.report.path}: the log needs at least 2 samples with "
                       "increasing time")
    bounds = sorted(set([0, *cuts, row]))
    segs = [(a, b) for a, b in itertools.pairwise(bounds) if b > a]
    h = impulse_response(cfg.detection.filter, fs)
    lg = LogSamples(reader.report.path, res, 0, row, segs, fs, h)
    log.info("%s: %d samples, %d segments, %.1f Hz, %s form", reader.report.path, row,
             len(segs), fs, res.form)
    arr = {f: np.concatenate(v) for f, v in parts.items()}
    return CalibrationData(arr["t"], arr["q"], arr["qd"], arr["qdd"], arr["tau"], [lg])
