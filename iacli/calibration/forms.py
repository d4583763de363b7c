"""The two row forms ``iacli calibrate`` identifies on (``--form``).

* ``momentum`` (default when the detector uses it): the filtered rows of the
  acceleration-free form (:mod:`iacli.calibration.momentum_rows`); a row's noise is the
  filtered measurement noise;
* ``per_sample``: the paper's rows with the acceleration source and ``acceleration_error``
  (:mod:`iacli.calibration.regression`).

Each form gives the same four things: the samples it can use (rows it cannot evaluate are
dropped, the filter restarting after each, as the detector does), the filtered linear model,
where the signal leaves the *declared* filtered envelope, the filtered declared per-sample
term ``coulomb_extra + disturbance``, and level 1's rows on a (calibrated) box.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.data import CalibrationData
from iacli.calibration.identify import Level1Rows, level1_rows, without_per_sample_terms
from iacli.calibration.lp import CalibrationError
from iacli.calibration.momentum_rows import (
    kept_rows,
    level1_rows_momentum,
    momentum_pass,
    momentum_regression,
    per_sample_filtered,
    sample_rows,
)
from iacli.calibration.regression import FilteredModel, build_regression, filter_all, filter_bounds
from iacli.config import Config
from iacli.dynamics.envelope import Method, torque_envelope
from iacli.dynamics.model import RobotModel
from iacli.errors import LogError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

FORMS = ("auto", "momentum", "per_sample")
FRICTION_NEEDS_PER_SAMPLE = (
    "calibrate: --friction (level 1's minimax friction fit) works on per-sample rows: add "
    "--form per_sample, or use level 2, which identifies the declared friction intervals on "
    "momentum rows")


def resolve_form(cfg: Config, form: str) -> str:
    """The form to read the logs for: ``auto`` is the config's ``detection.form`` (which
    may be ``auto`` too: then each log resolves as the detector resolves it, momentum when
    it carries measured velocities, :func:`iacli.calibration.tasks.read_logs`)."""
    if form not in FORMS:
        raise CalibrationError(f"calibrate: form must be one of {', '.join(FORMS)}, got "
                               f"{form!r}")
    return cfg.detection.form if form == "auto" else form


@dataclass
class Prepared:
    """The calibration samples in one form: ``data`` (after dropping ``dropped`` rows),
    ``fm`` the filtered linear model of the declared box, ``outside`` (T, n) the filtered
    signal outside the declared filtered envelope, ``declared_noise`` the filtered
    (lower, upper) (T, n) of the declared ``coulomb_extra + disturbance``."""

    data: CalibrationData
    dropped: int
    fm: FilteredModel
    outside: BoolArray
    declared_noise: tuple[FloatArray, FloatArray]
    warnings: list[str] = field(default_factory=list)


class RowForm(Protocol):
    name: str

    def prepare(self, model: RobotModel, data: CalibrationData) -> Prepared: ...

    def level1_rows(self, model: RobotModel, data: CalibrationData, use: BoolArray,
                    friction: bool) -> Level1Rows: ...


def _per_sample_term(cfg: Config) -> tuple[FloatArray, FloatArray]:
    """Declared ``coulomb_extra + disturbance`` (lo, hi) (n,), configured order."""
    terms = cfg.terms
    lo = np.array([a.lo + b.lo for a, b in zip(terms.coulomb_extra, terms.disturbance,
                                               strict=True)])
    hi = np.array([a.hi + b.hi for a, b in zip(terms.coulomb_extra, terms.disturbance,
                                               strict=True)])
    return lo, hi


def _drop(data: CalibrationData, bad: BoolArray, warnings: list[str], what: str
          ) -> CalibrationData:
    """``data`` without the ``bad`` rows; a log left without any is an error."""
    if not bad.any():
        return data
    for lg in data.logs:
        k = int(bad[lg.start:lg.stop].sum())
        if k == lg.samples:
            raise LogError(f"{lg.path}: no usable samples (every {what} is non-finite: "
                           "absurd positions or velocities?)")
        if k:
            warnings.append(f"{lg.path}: {k} sample(s) with a non-finite {what} dropped (the "
                            "filter restarts after each, as in detect)")
    out = data.drop(bad)
    if out.size == 0:
        raise CalibrationError(f"calibrate: no sample with a finite {what}")
    return out


class PerSampleForm:
    """The paper's rows (module docstring)."""

    name = "per_sample"

    def __init__(self, method: Method = "exact", backend: str = "auto") -> None:
        self.method = method
        self.backend = backend

    def prepare(self, model: RobotModel, data: CalibrationData) -> Prepared:
        warnings: list[str] = []
        with np.errstate(all="ignore"):
            env = torque_envelope(model, data.q, data.qd, (data.qdd, data.qdd),
                                  method=self.method, backend=self.backend)
        bad = np.asarray(~(np.isfinite(env.lower).all(axis=1)
                           & np.isfinite(env.upper).all(axis=1)
                           & np.isfinite(data.tau).all(axis=1)), dtype=bool)
        data = _drop(data, bad, warnings, "envelope")
        dl, dh = filter_bounds(data, env.lower[~bad], env.upper[~bad])
        x_f = filter_all(data, data.tau)
        lo, hi = _per_sample_term(model.config)
        dec = filter_bounds(data, np.broadcast_to(lo, data.tau.shape).copy(),
                            np.broadcast_to(hi, data.tau.shape).copy())
        return Prepared(data, int(bad.sum()), build_regression(model, data, self.method,
                                                             backend=self.backend),
                        (x_f < dl) | (x_f > dh), dec, warnings)

    def level1_rows(self, model: RobotModel, data: CalibrationData, use: BoolArray,
                    friction: bool) -> Level1Rows:
        return level1_rows(model, data, use, friction, self.method, self.backend)


class MomentumForm:
    """The acceleration-free rows (module docstring)."""

    name = "momentum"

    def prepare(self, model: RobotModel, data: CalibrationData) -> Prepared:
        warnings: list[str] = []
        bad, rows = sample_rows(model, data)
        kept = kept_rows(rows, data, bad)
        data = _drop(data, bad, warnings, "momentum row")
        mp = momentum_pass(model, data, kept)
        outside = ((mp.signal < mp.lower) | (mp.signal > mp.upper)) & mp.stepped[:, None]
        lo, hi = _per_sample_term(model.config)
        return Prepared(data, int(bad.sum()), momentum_regression(model, data, mp), outside,
                        per_sample_filtered(mp, lo, hi), warnings)

    def level1_rows(self, model: RobotModel, data: CalibrationData, use: BoolArray,
                    friction: bool) -> Level1Rows:
        if friction:
            raise CalibrationError(FRICTION_NEEDS_PER_SAMPLE)
        return level1_rows_momentum(momentum_pass(without_per_sample_terms(model), data), use)


def row_form(form: str, method: Method = "exact", backend: str = "auto") -> RowForm:
    """The :class:`RowForm` of the form the logs were read for
    (:attr:`~iacli.calibration.data.CalibrationData.form`); ``backend``: the exact
    envelope's (:func:`~iacli.dynamics.envelope.torque_envelope`), ``auto`` deciding per
    call: give :func:`envelope_backend` of all the logs' samples so that every log's rows
    come from the same one."""
    return MomentumForm() if form == "momentum" else PerSampleForm(method, backend)


COMPILED_FROM = 2_000
"""The per-sample rows use the compiled exact envelope from this many calibration samples
(all logs together) on. Lower than ``auto``'s threshold (:data:`iacli.dynamics.exact.
AUTO_MIN_SAMPLES`): the rows need the envelope of an interval acceleration (the
acceleration error), where the numpy code is slow. Measured on bench_calibrate's 40,000
samples (8 logs): the rows took 21.7 s with numpy, 5.0 s compiled; loading the cached
kernel costs ~0.9 s once per process."""


def envelope_backend(samples: int) -> str:
    """The exact envelope's backend for ``samples`` calibration samples in all (decided on
    all the logs, not on each: every log's rows from the same code)."""
    return "compiled" if samples >= COMPILED_FROM else "numpy"
