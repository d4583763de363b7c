"""The per-log work of ``calibrate``, as tasks a mapper runs here or on a cluster.

Reading a log and building its filtered rows (:func:`prepare_logs`), and level 1's rows on
the calibrated box (:func:`level1_rows_logs`), depend on that log alone (each log has its
own filter, restarted at its interruptions), so each is one task per log of a
:class:`~iacli.calibration.mapper.Mapper`, here or on a Dask cluster; the parts are joined
in the logs' order, so the result is the same either way (the exact envelope's backend of the
per-sample rows is decided on all the logs' samples, as if they were one). A task's error
(a bad log) is the run's: a calibration needs every log. On a cluster the workers read the
logs, so they must be at the same paths there (made absolute, :func:`task_path`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.data import CalibrationData, collect_log, concat
from iacli.calibration.forms import Prepared, envelope_backend, row_form
from iacli.calibration.identify import Level1Rows
from iacli.calibration.mapper import Mapper, serial_map
from iacli.calibration.regression import FilteredModel
from iacli.dynamics.envelope import Method
from iacli.dynamics.model import RobotModel
from iacli.errors import IacliError

T = TypeVar("T")


def _rows_cat(parts: Sequence[T], per_row: tuple[str, ...]) -> T:
    """``parts[0]`` with its ``per_row`` arrays (leading axis: samples) replaced by the
    parts' concatenation; every other field is the same in every part."""
    first = parts[0]
    if len(parts) == 1:
        return first
    values = {f.name: getattr(first, f.name) for f in fields(first)}   # type: ignore[arg-type]
    for name in per_row:
        values[name] = np.concatenate([getattr(p, name) for p in parts])
    return type(first)(**values)


_FM_ROWS = ("phi", "fric", "y", "e_lo", "e_hi", "use")
_L1_ROWS = ("fa", "fb", "fl0", "fu0", "x_f", "use")


@dataclass(frozen=True)
class ReadTask:
    """One log to read (``form``: the form to read it for, ``auto`` resolved per log;
    ``shown``: its name in results and messages)."""

    model: RobotModel
    path: Path
    form: str
    shown: str


def named_as_given(exc: BaseException, path: Path, shown: str) -> BaseException:
    """``exc`` (an iacli error naming ``path``) naming the log as the user gave it."""
    if shown == str(path) or not isinstance(exc, IacliError) or str(path) not in str(exc):
        return exc
    return type(exc)(str(exc).replace(str(path), shown))


def read_log(task: ReadTask) -> CalibrationData:
    """One log's samples (:func:`~iacli.calibration.data.collect_log`), named as given
    (in its errors too)."""
    try:
        data = collect_log(task.model, task.path, task.form)
    except IacliError as exc:
        raise named_as_given(exc, task.path, task.shown) from None
    if task.shown != str(task.path):
        data.logs = [replace(lg, path=task.shown, result=replace(lg.result, path=task.shown))
                     for lg in data.logs]
    return data


def task_path(path: str | Path, mapper: Mapper) -> Path:
    """The path a task opens: absolute (not resolved: a symlink keeps its name) when the
    mapper runs elsewhere (``mapper.remote``: a worker has its own working directory)."""
    p = Path(path)
    if not getattr(mapper, "remote", False) or p.is_absolute():
        return p
    return Path.cwd() / p            # not normalized: "link/../x" still follows the link


def read_logs(model: RobotModel, paths: Sequence[str | Path], form: str = "auto",
              mapper: Mapper = serial_map) -> CalibrationData:
    """Every log read as the detector reads it, one task per log, joined in order; every
    log must resolve to the same form. Raises :class:`~iacli.errors.LogError` for an
    unusable log (the first in the logs' order)."""
    parts: list[CalibrationData] = mapper(read_log, [
        ReadTask(model, task_path(p, mapper), form, str(p)) for p in paths])
    return concat(parts)


@dataclass(frozen=True)
class PrepareTask:
    """One log's samples (``data``, rows from 0) to turn into rows of the declared box
    (``backend``: the exact envelope's, decided on all the logs' samples)."""

    model: RobotModel
    data: CalibrationData
    method: Method
    backend: str


def prepare_log(task: PrepareTask) -> Prepared:
    """One log's rows (:meth:`~iacli.calibration.forms.RowForm.prepare`)."""
    return row_form(task.data.form, task.method, task.backend).prepare(task.model, task.data)


def prepare_logs(model: RobotModel, paths: Sequence[str | Path], form: str, method: Method,
                 mapper: Mapper = serial_map) -> Prepared:
    """Every log's :class:`~iacli.calibration.forms.Prepared` rows: the logs read
    (:func:`read_logs`), then one task per log for its rows, joined in order."""
    data = read_logs(model, paths, form, mapper)
    backend = envelope_backend(data.size)
    parts: list[Prepared] = mapper(prepare_log, [PrepareTask(model, part, method, backend)
                                                 for part in data.split()])
    fm: FilteredModel = _rows_cat([p.fm for p in parts], _FM_ROWS)
    return Prepared(concat([p.data for p in parts]), sum(p.dropped for p in parts), fm,
                    np.concatenate([p.outside for p in parts]),
                    (np.concatenate([p.declared_noise[0] for p in parts]),
                     np.concatenate([p.declared_noise[1] for p in parts])),
                    [w for p in parts for w in p.warnings])


@dataclass(frozen=True)
class Level1Task:
    """One log's samples (``data``, rows from 0), the rows to fit (``use``), on ``model``
    (the calibrated box)."""

    model: RobotModel
    data: CalibrationData
    use: NDArray[np.bool_]
    friction: bool
    method: Method
    backend: str


def level1_log(task: Level1Task) -> Level1Rows:
    """Level 1's rows of one log (:meth:`~iacli.calibration.forms.RowForm.level1_rows`)."""
    form = row_form(task.data.form, task.method, task.backend)
    return form.level1_rows(task.model, task.data, task.use, task.friction)


def level1_rows_logs(model: RobotModel, data: CalibrationData, use: NDArray[np.bool_],
                     friction: bool, method: Method, mapper: Mapper = serial_map
                     ) -> Level1Rows:
    """Level 1's rows of every log of ``data`` (``use`` (T,)), one task per log, joined in
    order."""
    backend = envelope_backend(data.size)
    tasks = [Level1Task(model, part, use[lg.start:lg.stop], friction, method, backend)
             for part, lg in zip(data.split(), data.logs, strict=True)]
    rows: Level1Rows = _rows_cat(mapper(level1_log, tasks), _L1_ROWS)
    return rows
