"""Before/after comparison: the detector with the declared and the calibrated config on
the calibration logs and on held-out logs (``iacli calibrate --hold-out``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from iacli.calibration.identify import OutlierSpan
from iacli.config import Config
from iacli.detection.detector import Detector, log_spec
from iacli.detection.results import BlockSink, DetectionResult
from iacli.dynamics.model import build_model


@dataclass
class Comparison:
    """One log through both configs: ``before``/``after`` detection results (events are
    false alarms on a free-motion log) and the sinks that saw their blocks."""

    path: str
    role: str                      # "calibration" or "hold-out"
    before: DetectionResult
    after: DetectionResult
    sink_before: Any
    sink_after: Any


def compare(before: Config, after: Config, logs: list[tuple[Path, str]],
            method: str = "exact", jobs: int = 1,
            sink: Callable[[int], BlockSink] | None = None) -> list[Comparison]:
    """Run the detector with both configs over every ``(log, role)``; ``sink(n)`` makes a
    block sink per run (e.g. a plot buffer)."""
    from iacli.logs import open_log

    dets = [Detector(build_model(c), method, jobs) for c in (before, after)]  # their form
    out = []
    for path, role in logs:
        res = []
        sinks: list[Any] = []
        for cfg, det in zip((before, after), dets, strict=True):
            s = sink(cfg.n) if sink is not None else None
            res.append(det.run(open_log(path, log_spec(cfg)), (s,) if s is not None else ()))
            sinks.append(s)
        out.append(Comparison(res[0].path, role, res[0], res[1], sinks[0], sinks[1]))
    return out


def flagged_spans(spans: list[OutlierSpan], comps: list[Comparison]) -> list[bool]:
    """Per outlier span of the calibration logs: does the calibrated detector raise an
    event from its first flagged row to the end of its excluded rows (the filtered effect
    lags the cause; ``comps``: :func:`compare` of the same logs)?"""
    after = {c.path: c.after.events for c in comps if c.role == "calibration"}
    out = []
    for sp in spans:
        end = sp.excluded_end if math.isfinite(sp.excluded_end) else sp.t_end
        out.append(any(e.t_start <= end and e.t_end >= sp.t_start
                       for e in after.get(sp.log, [])))
    return out
