"""Before/after comparison: the detector with the declared and the calibrated config on
the calibration logs and on held-out logs (``iacli calibrate --hold-out``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from iacli.calibration.identify import OutlierSpan
from iacli.calibration.mapper import Mapper, serial_map
from iacli.calibration.tasks import named_as_given, task_path
from iacli.config import Config
from iacli.detection.detector import Detector, log_spec
from iacli.detection.results import BlockSink, DetectionResult
from iacli.dynamics.model import RobotModel, build_model
from iacli.errors import IacliError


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


@dataclass(frozen=True)
class CompareTask:
    """One log through the detectors of two models (``sink(n)``: a block sink per run)."""

    before: RobotModel
    after: RobotModel
    path: Path
    role: str
    method: str = "exact"
    jobs: int = 1
    sink: Callable[[int], BlockSink] | None = None
    shown: str = ""
    """The log's name in the results (default: ``path``)."""


def compare_log(task: CompareTask) -> Comparison:
    """:class:`Comparison` of one log (:func:`compare`)."""
    from iacli.logs import open_log

    res = []
    sinks: list[Any] = []
    for model in (task.before, task.after):
        det = Detector(model, task.method, task.jobs)           # the config's form
        s = task.sink(model.n) if task.sink is not None else None
        try:
            r = det.run(open_log(task.path, log_spec(model.config)),
                        (s,) if s is not None else ())
        except IacliError as exc:
            raise named_as_given(exc, task.path, task.shown or str(task.path)) from None
        res.append(replace(r, path=task.shown) if task.shown and task.shown != str(task.path)
                   else r)
        sinks.append(s)
    return Comparison(res[0].path, task.role, res[0], res[1], sinks[0], sinks[1])


def compare(before: Config, after: Config, logs: list[tuple[Path, str]],
            method: str = "exact", jobs: int = 1,
            sink: Callable[[int], BlockSink] | None = None,
            mapper: Mapper = serial_map) -> list[Comparison]:
    """Run the detector with both configs over every ``(log, role)``, one task per log
    (``mapper``: :mod:`iacli.calibration.mapper`; on a cluster a task opens the log by
    its absolute path, :func:`~iacli.calibration.tasks.task_path`, and names it as given);
    ``sink(n)`` makes a block sink per run (e.g. a plot buffer)."""
    mb, ma = build_model(before), build_model(after)
    out: list[Comparison] = mapper(compare_log, [
        CompareTask(mb, ma, task_path(path, mapper), role, method, jobs, sink, str(path))
        for path, role in logs])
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
