"""``calibrate``: from a declared config and free-motion logs to a calibrated config.

1. Read the logs as the detector does (:mod:`iacli.calibration.data`), one task per log
   with its rows (step 2; :mod:`iacli.calibration.tasks`: here or on a Dask cluster).
2. Build the filtered linear model in the chosen row form (:mod:`iacli.calibration.forms`:
   the acceleration-free momentum rows by default, or the paper's per-sample rows), fit it
   by bounded least squares and flag outliers: spans whose residual is more than
   ``outlier_threshold`` robust sigmas beyond the model's slack (a collision, a bump),
   excluded from the fit and reported, never swallowed into ``[d]``.
3. Level 2 (set membership, :func:`~iacli.calibration.membership.level2`): the tightest
   interval of every uncertain parameter over the parameters that explain every sample
   within the per-joint noise bound (the smallest bound any parameter of the box achieves,
   inflated by the margin); mapped back to the config's barycentric box (mass, COM,
   inertia about the COM), soundly, never outside the declared box.
4. Level 1 (:func:`~iacli.calibration.identify.level1`): on the final box, the smallest
   per-sample term ``coulomb_extra + disturbance`` per joint (and with ``friction=True``
   viscous and Coulomb intervals inside the declared ones) for which the detector's
   filtered envelope contains every sample, widened by the margin but never beyond the
   declared term (``noise: declared``; a term the data need outside it is an error: the
   declared box does not explain the logs), then split back into ``coulomb_extra`` and
   ``disturbance``, each inside its declared interval.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.data import CalibrationData
from iacli.calibration.excitation import Excitation, excitation
from iacli.calibration.forms import FORMS, FRICTION_NEEDS_PER_SAMPLE, resolve_form, row_form
from iacli.calibration.identify import (
    Level1,
    Level1Rows,
    OutlierSpan,
    find_outliers,
    level1,
    robust_fit,
)
from iacli.calibration.lp import CalibrationError
from iacli.calibration.mapper import Mapper, serial_map
from iacli.calibration.membership import NOISE_MODES, Level2, level2
from iacli.calibration.regression import FilteredModel
from iacli.calibration.tasks import level1_rows_logs, prepare_logs
from iacli.config import INERTIA_KEYS, Config, Interval, LinkUncertainty, Payload
from iacli.dynamics.envelope import Method
from iacli.dynamics.interval import exact_down, exact_up
from iacli.dynamics.model import BodyBox, build_model

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

LEVELS = (1, 2)
OUTLIER_MODES = ("exclude", "keep")


@dataclass(frozen=True)
class CalibrationOptions:
    """``level`` 1 (disturbance, and friction if asked) or 2 (set membership first);
    ``margin`` fraction (0.1: the envelope 10 % wider than the tightest one, and level 2's
    noise bounds 10 % above the smallest); ``friction``: level 1 also fits viscous and
    Coulomb intervals; ``outliers``: ``exclude`` flagged spans from the fit (reported) or
    ``keep`` them; ``outlier_threshold`` in robust sigmas of the filtered residual;
    ``noise``: level 2's bound on what the model leaves unexplained, ``declared`` (the
    config's ``disturbance + coulomb_extra``: the true parameters stay inside whenever the
    declared model holds) or ``fit`` (the smallest bound the data allow, times 1 + margin:
    tighter, not guaranteed); ``form``: the rows identified on, ``momentum`` (no
    acceleration), ``per_sample`` (the paper's) or ``auto`` (the detector's form,
    :func:`~iacli.calibration.forms.resolve_form`)."""

    level: int = 2
    margin: float = 0.10
    friction: bool = False
    method: Method = "exact"
    outliers: str = "exclude"
    outlier_threshold: float = 8.0
    noise: str = "declared"
    form: str = "auto"


@dataclass(frozen=True)
class Quantity:
    """One calibrated quantity: key path in the config, unit, declared and calibrated
    intervals; ``identified``: the data shrank it to below 99 % of the declared width."""

    key: str
    unit: str
    declared: tuple[float, float]
    calibrated: tuple[float, float]

    @property
    def identified(self) -> bool:
        wd = self.declared[1] - self.declared[0]
        wc = self.calibrated[1] - self.calibrated[0]
        return wd > 0 and wc < 0.99 * wd

    @property
    def changed(self) -> bool:
        return self.declared != self.calibrated


@dataclass
class CalibrationResult:
    """What :func:`calibrate` found; ``config`` is the calibrated configuration."""

    config: Config
    declared: Config
    options: CalibrationOptions
    data: CalibrationData = field(repr=False)
    used: int
    excluded: int
    dropped: int
    """Samples dropped for a non-finite envelope (before ``used``)."""
    outliers: list[OutlierSpan]
    sigma: list[float]
    quantities: list[Quantity]
    level1: Level1
    level2: Level2 | None
    identifiable: bool
    elapsed_s: float
    warnings: list[str] = field(default_factory=list)
    form: str = "momentum"
    """The rows identified on (``momentum`` or ``per_sample``)."""
    excitation: Excitation | None = None
    """What the logs can determine (:mod:`iacli.calibration.excitation`)."""
    flagged: list[bool] | None = None
    """Per outlier span: the calibrated detector raises an event there (set by the CLI
    after replaying the logs, :func:`~iacli.calibration.evaluate.flagged_spans`)."""


def _ival(lo: float, hi: float) -> Interval:
    return Interval(float(lo), float(hi))


def _isq(lo: float, hi: float) -> tuple[float, float]:
    a, b = lo * lo, hi * hi
    top = math.nextafter(max(a, b), math.inf)
    if lo <= 0 <= hi:
        return 0.0, top
    return math.nextafter(min(a, b), -math.inf), top


def _imul(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    p = [a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]]
    return math.nextafter(min(p), -math.inf), math.nextafter(max(p), math.inf)


def _iadd(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    return math.nextafter(a[0] + b[0], -math.inf), math.nextafter(a[1] + b[1], math.inf)


def inertia_about_com(io: FloatArray, mass: tuple[float, float], com: FloatArray
                      ) -> FloatArray:
    """Sound enclosure (6, 2) of the inertia about the COM, ``I_o - m S(c)^T S(c)``, from
    enclosures of ``I_o`` (6, 2) (about the frame origin), the mass and the COM (3, 2)."""
    cx, cy, cz = ((float(com[a, 0]), float(com[a, 1])) for a in range(3))
    sx, sy, sz = _isq(*cx), _isq(*cy), _isq(*cz)

    def neg(p: tuple[float, float]) -> tuple[float, float]:
        return (-p[1], -p[0])

    k = [_iadd(sy, sz), neg(_imul(cx, cy)), _iadd(sx, sz), neg(_imul(cx, cz)),
         neg(_imul(cy, cz)), _iadd(sx, sy)]
    out = np.empty((6, 2))
    for i in range(6):
        mk = _imul(mass, k[i])
        out[i] = [math.nextafter(io[i, 0] - mk[1], -math.inf),
                  math.nextafter(io[i, 1] - mk[0], math.inf)]
    return out


def _body_box(b: BodyBox, l2: Level2, bi: int
              ) -> tuple[Interval, FloatArray, Interval | None, FloatArray | None]:
    """Calibrated mass, absolute COM (3, 2), inertia scale or entries (6, 2)."""
    k0 = 10 * bi
    mass = (max(b.mass.lo, float(l2.lo[k0])), min(b.mass.hi, float(l2.hi[k0])))
    com = l2.com[bi]
    io = np.stack([l2.lo[k0 + 4:k0 + 10], l2.hi[k0 + 4:k0 + 10]], axis=1)
    ic = inertia_about_com(io, mass, com)
    if b.ic_box is None:
        assert b.inertia_scale is not None
        s_lo, s_hi = b.inertia_scale.lo, b.inertia_scale.hi
        for i in (0, 2, 5):
            ref = float(b.ic_ref[i])
            if ref > 0:
                s_lo = max(s_lo, ic[i, 0] / ref * (1 - 1e-15))
                s_hi = min(s_hi, ic[i, 1] / ref * (1 + 1e-15))
        if s_lo > s_hi:
            s_lo, s_hi = b.inertia_scale.lo, b.inertia_scale.hi
        return _ival(*mass), com, _ival(s_lo, s_hi), None
    box = np.stack([np.maximum(b.ic_box[:, 0], ic[:, 0]),
                    np.minimum(b.ic_box[:, 1], ic[:, 1])], axis=1)
    bad = box[:, 0] > box[:, 1]
    box[bad] = b.ic_box[bad]
    return _ival(*mass), com, None, box


def _apply_level2(cfg: Config, fm: FilteredModel, l2: Level2
                  ) -> tuple[Config, list[Quantity]]:
    quantities: list[Quantity] = []
    links = {lu.link: lu for lu in cfg.links}
    payloads = {p.name: p for p in cfg.payloads}
    new_links = dict(links)
    new_payloads = dict(payloads)
    info = cfg.urdf_info
    for bi, b in enumerate(fm.bodies):
        mass, com, scale, entries = _body_box(b, l2, bi)
        if b.name in links:
            lu = links[b.name]
            key = f"uncertainty.links.{b.name}"
            inert = info.links[b.name]
            com0 = inert.com if inert is not None else np.zeros(3)
            offs = tuple(lu.com_offset[a] if np.array_equal(com[a], b.com[a]) else
                         Interval(exact_down(Fraction(com[a, 0]) - Fraction(com0[a])),
                                  exact_up(Fraction(com[a, 1]) - Fraction(com0[a])))
                         for a in range(3))
            offs3 = (offs[0], offs[1], offs[2])
            new_links[b.name] = LinkUncertainty(
                b.name, mass, offs3, scale,
                None if entries is None else tuple(_ival(*e) for e in entries))
            for a in range(3):
                quantities.append(Quantity(f"{key}.com.{'xyz'[a]}", "m",
                                           (lu.com_offset[a].lo, lu.com_offset[a].hi),
                                           (offs[a].lo, offs[a].hi)))
            decl_scale, decl_entries = lu.inertia_scale, lu.inertia_entries
            decl_mass = lu.mass
        else:
            p = payloads[b.name]
            key = f"uncertainty.payload.{b.name}"
            coms = tuple(_ival(*com[a]) for a in range(3))
            new_payloads[b.name] = Payload(p.name, p.link, mass, (coms[0], coms[1], coms[2]),
                                           tuple(_ival(*e) for e in entries)
                                           if entries is not None else p.inertia)
            for a in range(3):
                quantities.append(Quantity(f"{key}.com.{'xyz'[a]}", "m",
                                           (p.com[a].lo, p.com[a].hi), (coms[a].lo, coms[a].hi)))
            decl_scale, decl_entries, decl_mass = None, p.inertia, p.mass
        quantities.insert(len(quantities) - 3, Quantity(f"{key}.mass", "kg",
                                                       (decl_mass.lo, decl_mass.hi),
                                                       (mass.lo, mass.hi)))
        if scale is not None and decl_scale is not None:
            quantities.append(Quantity(f"{key}.inertia.scale", "1",
                                       (decl_scale.lo, decl_scale.hi), (scale.lo, scale.hi)))
        elif entries is not None and decl_entries is not None:
            for i, nm in enumerate(INERTIA_KEYS):
                quantities.append(Quantity(f"{key}.inertia.{nm}", "kg·m^2",
                                           (decl_entries[i].lo, decl_entries[i].hi),
                                           (float(entries[i, 0]), float(entries[i, 1]))))
    terms = cfg.terms
    changes: dict[str, list[Interval]] = {k: list(getattr(terms, k))
                                          for k in ("rotor_inertia", "viscous", "coulomb")}
    for k, col in enumerate(fm.columns):
        if col.kind == "body":
            continue
        changes[col.kind][col.joint] = _ival(l2.lo[k], l2.hi[k])
        unit = {"rotor_inertia": "kg·m^2", "viscous": "N·m·s/rad", "coulomb": "N·m"}[col.kind]
        sect = "motors" if col.kind == "rotor_inertia" else "friction"
        quantities.append(Quantity(f"{sect}.{col.kind}.{cfg.joints[col.joint]}", unit,
                                   (col.lo, col.hi), (float(l2.lo[k]), float(l2.hi[k]))))
    new_terms = replace(terms, rotor_inertia=tuple(changes["rotor_inertia"]),
                        viscous=tuple(changes["viscous"]), coulomb=tuple(changes["coulomb"]))
    new = replace(cfg, terms=new_terms,
                  links=tuple(new_links[lu.link] for lu in cfg.links),
                  payloads=tuple(new_payloads[p.name] for p in cfg.payloads))
    return new, quantities


def validate_options(opt: CalibrationOptions) -> None:
    """Raise :class:`CalibrationError` for an invalid combination of options."""
    if opt.level not in LEVELS:
        raise CalibrationError(f"calibrate: level must be 1 or 2, got {opt.level}")
    if opt.noise not in NOISE_MODES:
        raise CalibrationError(f"calibrate: noise must be declared or fit, got {opt.noise!r}")
    if opt.form not in FORMS:
        raise CalibrationError(f"calibrate: form must be one of {', '.join(FORMS)}, got "
                               f"{opt.form!r}")
    if opt.outliers not in OUTLIER_MODES:
        raise CalibrationError(f"calibrate: outliers must be exclude or keep, got "
                               f"{opt.outliers!r}")
    if not (opt.margin >= 0 and math.isfinite(opt.margin)):
        raise CalibrationError(f"calibrate: margin must be >= 0, got {opt.margin}")
    if opt.friction and opt.level == 2:
        raise CalibrationError("calibrate: --friction fits friction in level 1 (a minimax "
                               "fit, not guaranteed to contain the true values); level 2 "
                               "already identifies the friction intervals the config declares"
                               " by set membership: use --level 1 --friction")


def _split_per_sample(total: FloatArray, ce: tuple[Interval, ...],
                      dist: tuple[Interval, ...]) -> tuple[list[Interval], list[Interval]]:
    """Level 1's per-sample term ``total`` (n, 2) back into ``coulomb_extra`` and
    ``disturbance`` (the detector only sees their sum; the data cannot tell them apart).
    ``coulomb_extra`` is kept as declared and the disturbance takes the rest,
    ``[lo - c_lo, hi - c_hi]``; when ``total`` is narrower than ``coulomb_extra``, the
    disturbance becomes a point and ``coulomb_extra`` the rest. When ``total`` lies inside
    the declared sum, both stay inside their declared intervals; the sum is ``total``
    (outward)."""
    ce_out: list[Interval] = []
    d_out: list[Interval] = []
    for j in range(total.shape[0]):
        c, d = ce[j], dist[j]
        lo, hi = float(total[j, 0]), float(total[j, 1])
        inside = lo >= c.lo + d.lo and hi <= c.hi + d.hi
        if hi - lo >= c.hi - c.lo:
            d_lo = math.nextafter(lo - c.lo, -math.inf)
            d_hi = math.nextafter(hi - c.hi, math.inf)
            if inside:
                d_lo, d_hi = max(d.lo, d_lo), min(d.hi, d_hi)
            ce_out.append(c)
            d_out.append(Interval(min(d_lo, d_hi), max(d_lo, d_hi)))
            continue
        a, b = hi - c.hi, lo - c.lo           # points x with [lo, hi] - x inside c
        x = (min(max(0.5 * (d.lo + d.hi), max(a, d.lo)), min(b, d.hi)) if inside
             else 0.5 * (a + b))
        c_lo = math.nextafter(lo - x, -math.inf)
        c_hi = math.nextafter(hi - x, math.inf)
        if inside:
            c_lo, c_hi = max(c.lo, c_lo), min(c.hi, c_hi)
        ce_out.append(Interval(min(c_lo, c_hi), max(c_lo, c_hi)))
        d_out.append(Interval(x, x))
    return ce_out, d_out


def _check_level1(cfg: Config, l1: Level1, warnings: list[str]) -> None:
    """``--noise fit``: a per-sample term outside the declared one is allowed, with a
    warning (with ``--noise declared`` level 1 keeps it inside or fails)."""
    for j, name in enumerate(cfg.joints):
        c, d = cfg.terms.coulomb_extra[j], cfg.terms.disturbance[j]
        lo, hi = c.lo + d.lo, c.hi + d.hi
        need = l1.needed[j]
        if need[0] < lo or need[1] > hi:
            warnings.append(f"level 1: {name} needs coulomb_extra + disturbance "
                            f"[{need[0]:.4g}, {need[1]:.4g}] N·m, declared [{lo:.4g}, "
                            f"{hi:.4g}]: calibrated outside the declared interval "
                            "(--noise fit)")


def _apply_level1(cfg: Config, new_cfg: Config, l1: Level1, opt: CalibrationOptions,
                  quantities: list[Quantity]) -> Config:
    terms = new_cfg.terms
    ce, dist = _split_per_sample(l1.total, cfg.terms.coulomb_extra, cfg.terms.disturbance)
    new_terms = replace(terms, disturbance=tuple(dist), coulomb_extra=tuple(ce))
    for j, name in enumerate(cfg.joints):
        for key, decl, cal in (("disturbance", cfg.terms.disturbance[j], dist[j]),
                               ("friction.coulomb_extra", cfg.terms.coulomb_extra[j], ce[j])):
            quantities.append(Quantity(f"{key}.{name}", "N·m", (decl.lo, decl.hi),
                                       (cal.lo, cal.hi)))
    if opt.friction and l1.viscous is not None and l1.coulomb is not None:
        new_terms = replace(new_terms, viscous=tuple(_ival(*v) for v in l1.viscous),
                            coulomb=tuple(_ival(*v) for v in l1.coulomb))
        quantities[:] = [q for q in quantities if not q.key.startswith(
            ("friction.viscous", "friction.coulomb."))]
        for j, name in enumerate(cfg.joints):
            for kind, arr in (("viscous", l1.viscous), ("coulomb", l1.coulomb)):
                d = getattr(cfg.terms, kind)[j]
                quantities.append(Quantity(f"friction.{kind}.{name}",
                                           "N·m·s/rad" if kind == "viscous" else "N·m",
                                           (d.lo, d.hi), (float(arr[j, 0]), float(arr[j, 1]))))
    return replace(new_cfg, terms=new_terms)


def _screen(fm: FilteredModel, data: CalibrationData, cfg: Config, opt: CalibrationOptions,
            outside: NDArray[np.bool_], warnings: list[str]
            ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], list[OutlierSpan], FloatArray]:
    """Robust fit and outlier screening: (theta, c, excluded rows, spans, sigma)."""
    use = fm.use
    theta, c = robust_fit(fm, use)
    excl, spans, sigma = find_outliers(fm, data, theta, c, use, opt.outlier_threshold,
                                       cfg.detection.merge_gap, cfg.joints, outside)
    for _ in range(3 if opt.outliers == "exclude" else 0):   # refit without the outliers
        if not excl.any() or not (use & ~excl).any():
            break
        theta, c = robust_fit(fm, use & ~excl)
        prev = excl
        excl, spans, sigma = find_outliers(fm, data, theta, c, use, opt.outlier_threshold,
                                           cfg.detection.merge_gap, cfg.joints, outside,
                                           clean=use & ~excl)
        if np.array_equal(prev, excl):
            break
    warnings.extend(outlier_messages(spans, opt.outliers))
    return theta, c, excl, spans, sigma


def outlier_messages(spans: list[OutlierSpan], outliers: str,
                     flagged: list[bool] | None = None) -> list[str]:
    """One warning per outlier span; ``flagged``: per span, whether the calibrated
    detector raises an event there (a contact), known once the calibrated config has been
    replayed (:func:`iacli.calibration.evaluate.flagged_spans`); None: not known yet."""
    out = []
    for k, sp in enumerate(spans):
        where = (f"{sp.log}: outlier {sp.t_start:.3f}-{sp.t_end:.3f} s on "
                 f"{', '.join(sp.joints)} ({sp.score:.0f} sigma beyond the model, "
                 + ("outside" if sp.declared_exceeded else "inside") + " the declared envelope)")
        if outliers == "keep":
            out.append(f"{where}: kept (--outliers keep): level 1 contains it (left out of "
                       "level 2)")
            continue
        flag = None if flagged is None else flagged[k]
        verdict = {None: "excluded from the fit",
                   True: "excluded from the fit; the calibrated detector flags it (a contact?)",
                   False: "excluded from the fit; the calibrated detector does not flag it "
                   "(unusual motion, or a contact smaller than the calibrated envelope; if it "
                   "was free motion, calibrate with --outliers keep)"}[flag]
        out.append(f"{where}: {verdict}")
    return out


def _level1(cfg: Config, opt: CalibrationOptions, rows: Level1Rows, kept: bool) -> Level1:
    """Level 1 on ``rows`` (the term inside the declared one with ``--noise declared``);
    ``kept``: rows level 2 did not fit are in (``--outliers keep``), so a failure is theirs
    on level 2's box, not the declared box's."""
    bounds = np.array([[[v.lo, v.hi], [k.lo, k.hi]] for v, k in
                       zip(cfg.terms.viscous, cfg.terms.coulomb, strict=True)])
    term = np.array([[c.lo + d.lo, c.hi + d.hi] for c, d in
                     zip(cfg.terms.coulomb_extra, cfg.terms.disturbance, strict=True)])
    try:
        return level1(rows, cfg.joints, opt.margin, bounds if opt.friction else None,
                      term if opt.noise == "declared" else None)
    except CalibrationError as err:
        if not kept:
            raise
        raise CalibrationError(
            f"{err}".replace("the declared box does not explain the logs", "the kept "
                             "outlier spans (--outliers keep) are not explained by the box "
                             "level 2 fitted on the other samples")
            .split(". Widen")[0] + ". Calibrate with --outliers exclude, or --noise fit"
        ) from None


def calibrate(cfg: Config, logs: list[Path], options: CalibrationOptions | None = None,
              mapper: Mapper = serial_map) -> CalibrationResult:
    """Calibrate ``cfg`` on free-motion ``logs`` (module docstring); ``mapper`` runs the
    per-log work (reading, rows), here or on a cluster (:mod:`iacli.calibration.tasks`)."""
    t0 = time.perf_counter()
    opt = options or CalibrationOptions()
    validate_options(opt)
    if opt.friction and resolve_form(cfg, opt.form) == "momentum":
        raise CalibrationError(FRICTION_NEEDS_PER_SAMPLE)
    model = build_model(cfg)
    prep = prepare_logs(model, logs, resolve_form(cfg, opt.form), opt.method, mapper)
    data, fm = prep.data, prep.fm
    form = row_form(data.form, opt.method)
    if opt.friction and form.name == "momentum":
        raise CalibrationError(FRICTION_NEEDS_PER_SAMPLE)
    warnings: list[str] = []
    for lg in data.logs:
        for w in [*lg.result.log.warnings, *lg.result.warnings]:
            warnings.append(f"{lg.path}: {w}")
    warnings.extend(prep.warnings)
    use = fm.use.copy()
    log.info("calibrate: %s rows of %d samples x %d joints, %d unknowns (%.1f s)", form.name,
             int(use.sum()), cfg.n, fm.p, time.perf_counter() - t0)
    theta, c, excl, spans, sigma = _screen(fm, data, cfg, opt, prep.outside, warnings)
    log.info("calibrate: %d outlier span(s), %d samples (%.1f s)", len(spans),
             int((use & excl).sum()), time.perf_counter() - t0)
    # level 2 never fits flagged rows (one robot of the declared box rarely explains them
    # with the rest, even inside the declared envelope, whose band takes the worst case
    # at every sample); --outliers keep applies to level 1
    fit2 = use & ~excl
    fit_rows = use & ~excl if opt.outliers == "exclude" else use
    if not fit_rows.any():
        raise CalibrationError("calibrate: every sample was flagged as an outlier")
    quantities: list[Quantity] = []
    l2: Level2 | None = None
    new_cfg = cfg
    identifiable = fm.p > 0 and any(col.lo < col.hi for col in fm.columns)
    if opt.level == 2 and identifiable:
        if not fit2.any():
            raise CalibrationError("calibrate: every sample was flagged as an outlier")
        l2 = level2(fm, fit2, theta, c, opt.margin, opt.noise, prep.declared_noise, cfg.joints,
                    mapper)
        warnings.extend(l2.warnings)
        new_cfg, quantities = _apply_level2(cfg, fm, l2)
        log.info("calibrate: level 2, %d LPs, %d working rows (%.1f s)", l2.lp_count,
                 l2.working_rows, time.perf_counter() - t0)
    elif opt.level == 2:
        warnings.append("level 2: the config declares no uncertain body parameter or "
                        "friction interval; only the disturbance is calibrated")
    new_model = build_model(new_cfg) if new_cfg is not cfg else model
    l1 = _level1(cfg, opt, level1_rows_logs(new_model, data, fit_rows, opt.friction,
                                            opt.method, mapper),
                 l2 is not None and bool((fit_rows & ~fit2).any()))
    log.info("calibrate: level 1, %d LPs (%.1f s)", l1.lp_count, time.perf_counter() - t0)
    rows = fit2 if fit2.any() else use
    noise = (l2.rho if l2 is not None and opt.noise == "fit" else 0.5 * np.asarray(
        prep.declared_noise[1] - prep.declared_noise[0])[rows].max(axis=0))
    exc = excitation(fm, rows, noise + np.asarray(fm.e_hi)[rows].mean(axis=0), cfg.joints)
    if opt.noise == "fit":
        _check_level1(cfg, l1, warnings)
    new_cfg = _apply_level1(cfg, new_cfg, l1, opt, quantities)
    # the per-sample term was sized for this form: pin it
    new_cfg = replace(new_cfg, detection=replace(new_cfg.detection, form=form.name))
    return CalibrationResult(new_cfg, cfg, opt, data, int(fm.use.sum()),
                             int((use & excl).sum()) if opt.outliers == "exclude" else 0,
                             prep.dropped, spans, sigma.tolist(), quantities, l1, l2,
                             identifiable, time.perf_counter() - t0, warnings, form.name,
                             excitation=exc)
