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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from iacli.config import Config
from iacli.detection.detector import DetectionResult, Detector, log_spec
from iacli.detection.filters import impulse_response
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
    rad/s^2 (``qdd`` the acceleration source, before ``acceleration_error``); ``tau``
    (T, n) the measured signal in N·m (a current log times ``motors.torque_per_amp``).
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

    def segments(self) -> list[tuple[int, int, FloatArray]]:
        """Every continuous segment as ``(start, stop, h)``."""
        return [(a, b, lg.h) for lg in self.logs for a, b in lg.segments]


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


def collect(model: RobotModel, paths: list[Path]) -> CalibrationData:
    """Read every log (raises :class:`~iacli.errors.LogError` for an unusable one)."""
    from iacli.logs import open_log

    cfg = model.config
    det = Detector(model, "exact", jobs=1)
    k = torque_constant(cfg)
    parts: dict[str, list[FloatArray]] = {f: [] for f in ("t", "q", "qd", "qdd", "tau")}
    logs: list[LogSamples] = []
    row = 0
    for path in paths:
        reader = open_log(path, log_spec(cfg))
        res, blocks = det.prepared(reader)
        start = row
        cuts: list[int] = []
        times: list[FloatArray] = []
        for b in blocks:
            times.append(b.t)
            cuts.extend((row + np.flatnonzero(b.restart)).tolist())
            parts["t"].append(b.t)
            parts["q"].append(b.q)
            parts["qd"].append(b.qd)
            parts["qdd"].append(b.qdd)
            parts["tau"].append(b.effort * k if k is not None else b.effort)
            row += b.t.size
        if row == start:
            raise LogError(f"{reader.report.path}: no usable samples (read "
                           f"{reader.report.samples})")
        steps = np.diff(np.concatenate(times))
        fs = 1.0 / float(np.median(steps)) if steps.size else 0.0
        if not fs > 0:
            raise LogError(f"{reader.report.path}: the log needs at least 2 samples with "
                           "increasing time")
        bounds = sorted(set([start, *cuts, row]))
        segs = [(a, b) for a, b in itertools.pairwise(bounds) if b > a]
        h = impulse_response(cfg.detection.filter, fs)
        logs.append(LogSamples(reader.report.path, res, start, row, segs, fs, h))
        log.info("%s: %d samples, %d segments, %.1f Hz", reader.report.path, row - start,
                 len(segs), fs)
    arr = {f: np.concatenate(v) for f, v in parts.items()}
    return CalibrationData(arr["t"], arr["q"], arr["qd"], arr["qdd"], arr["tau"], logs)
