"""What the detector consumes and produces: prepared input blocks, processed blocks (for
the report sinks) and the result of one log.

Arrays: (T, n) in configured joint order, the signal unit (N·m, or A with
``detection.signal: current``), unless stated otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from iacli.detection.events import Event
from iacli.logs.base import LogReport

FloatArray = NDArray[np.float64]


@dataclass
class PreparedBlock:
    """Samples ready for the envelope: ``t`` (T,) s; ``index`` (T,) sample numbers of the
    log; ``q``, ``qd``, ``qdd`` (T, n) rad, rad/s, rad/s^2 (``qdd``: the acceleration
    source, before ``acceleration_error``); ``effort`` (T, n) as logged (signal unit);
    ``restart`` (T,) the stream is interrupted before this sample (filters restart)."""

    t: FloatArray
    index: NDArray[np.int64]
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    effort: FloatArray
    restart: NDArray[np.bool_]


class BlockSink(Protocol):
    """Receives every processed block (reports: envelope.csv, MCAP, plots)."""

    def push(self, block: DetectedBlock) -> None: ...


@dataclass(frozen=True)
class DetectedBlock:
    """One processed block: ``t`` (T,) s, ``index`` (T,) sample numbers; ``signal``,
    ``lower``, ``upper`` (T, n) filtered, signal unit; ``residual`` (T, n) = filtered signal
    minus filtered nominal ``c_0`` (eq. 25); ``c0`` (T, n); ``excess`` (T, n) >= 0 outside;
    ``checked`` (T,) the samples actually compared (momentum form: not a segment's first
    sample, whose signal and band are 0 before any step), ``None``: all; ``q`` (T, n) the
    logged joint positions, rad (``None`` where not passed on)."""

    t: FloatArray
    index: NDArray[np.int64]
    signal: FloatArray
    lower: FloatArray
    upper: FloatArray
    c0: FloatArray
    excess: FloatArray
    checked: NDArray[np.bool_] | None = None
    q: FloatArray | None = None

    @property
    def residual(self) -> FloatArray:
        return np.asarray(self.signal - self.c0)

    @property
    def outside(self) -> NDArray[np.bool_]:
        """(T,) the sample is outside its envelope on some joint."""
        return np.asarray(np.any(self.excess > 0, axis=1))

    def take(self, rows: NDArray[np.bool_] | NDArray[np.int64] | slice) -> DetectedBlock:
        """The block restricted to ``rows`` (a boolean mask, indices or a slice of T)."""
        return DetectedBlock(self.t[rows], self.index[rows], self.signal[rows],
                             self.lower[rows], self.upper[rows], self.c0[rows],
                             self.excess[rows],
                             None if self.checked is None else self.checked[rows],
                             None if self.q is None else self.q[rows])


@dataclass
class DetectionResult:
    """Outcome of one log: events and everything the report needs."""

    path: str
    log: LogReport
    joints: tuple[str, ...]
    unit: str
    method: str
    acceleration_source: str
    filter: dict[str, Any]
    events: list[Event]
    samples: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    interruptions: list[tuple[float, float]] = field(default_factory=list)
    width_mean: list[float] = field(default_factory=list)
    width_min: list[float] = field(default_factory=list)
    accel_noise: list[float] | None = None
    velocity_noise: list[float] | None = None
    """Momentum form: robust estimate of the measured velocity's noise (1 sigma, rad/s)."""
    form: str = "per_sample"
    """``"momentum"`` or ``"per_sample"``: the form the envelope was computed in."""
    width_share: dict[str, list[float]] = field(default_factory=dict)
    """Momentum form: mean half-width per term and joint (N·m): parameters, disturbance,
    friction band, velocity error, rounding."""
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    duration_s: float = 0.0
    t_first: float | None = None

    @property
    def collision(self) -> bool:
        return bool(self.events)

    @property
    def unit_label(self) -> str:
        return "A" if self.unit == "current" else "N·m"
