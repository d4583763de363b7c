"""``calibrate``: from a declared config and free-motion logs to a calibrated config.

1. Read the logs as the detector does (:mod:`iacli.calibration.data`).
2. Build the filtered linear model (:mod:`iacli.calibration.regression`), fit it by
   bounded least squares and flag outliers: spans whose residual is more than
   ``outlier_threshold`` robust sigmas beyond the model's slack (a collision, a bump),
   excluded from the fit and reported, never swallowed into ``[d]``.
3. Level 2 (set membership, :func:`~iacli.calibration.identify.level2`): the tightest
   interval of every uncertain parameter over the parameters that explain every sample
   within the per-joint noise bound (the smallest bound any parameter of the box achieves,
   inflated by the margin); mapped back to the config's barycentric box (mass, COM,
   inertia about the COM), soundly, never outside the declared box.
4. Level 1 (:func:`~iacli.calibration.identify.level1`): on the final box, the smallest
   ``[d]`` per joint (and with ``friction=True`` viscous and Coulomb intervals) for which
   the filtered envelope contains every sample, then widened by the margin.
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

from iacli.calibration.data import CalibrationData, collect
from iacli.calibration.identify import (
    NOISE_MODES,
    Level1,
    Level2,
    OutlierSpan,
    find_outliers,
    level1,
    level2,
    robust_fit,
)
from iacli.calibration.lp import CalibrationError
from iacli.calibration.regression import (
    FilteredModel,
    build_regression,
    filter_all,
    filter_bounds,
)
from iacli.config import INERTIA_KEYS, Config, Interval, LinkUncertainty, Payload
from iacli.dynamics.envelope import Method, torque_envelope
from iacli.dynamics.interval import exact_down, exact_up
from iacli.dynamics.model import BodyBox, build_model
from iacli.errors import LogError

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
    tighter, not guaranteed)."""

    level: int = 2
    margin: float = 0.10
    friction: bool = False
    method: Method = "exact"
    outliers: str = "exclude"
    outlier_threshold: float = 8.0
    noise: str = "declared"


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


def calibrate(cfg: Config, logs: list[Path], options: CalibrationOptions | None = None
              ) -> CalibrationResult:
    """Calibrate ``cfg`` on free-motion ``logs`` (module docstring)."""
    t0 = time.perf_counter()
    opt = options or CalibrationOptions()
    validate_options(opt)
    model = build_model(cfg)
    data = collect(model, logs)
    warnings: list[str] = []
    for lg in data.logs:
        for w in [*lg.result.log.warnings, *lg.result.warnings]:
            warnings.append(f"{lg.path}: {w}")
    # the declared envelope: rows where it is not finite are dropped (the filter restarts
    # after them, as in the detector); where the signal leaves it, no robot of the
    # declared box explains the data
    with np.errstate(all="ignore"):
        env = torque_envelope(model, data.q, data.qd, (data.qdd, data.qdd), method=opt.method)
    bad = np.asarray(~(np.isfinite(env.lower).all(axis=1) & np.isfinite(env.upper).all(axis=1)
                       & np.isfinite(data.tau).all(axis=1)), dtype=bool)
    dropped = int(bad.sum())
    lower, upper = env.lower, env.upper
    if dropped:
        for lg in data.logs:
            k = int(bad[lg.start:lg.stop].sum())
            if k == lg.samples:
                raise LogError(f"{lg.path}: no usable samples (every envelope is non-finite:"
                               " absurd positions or velocities?)")
            if k:
                warnings.append(f"{lg.path}: {k} sample(s) with a non-finite envelope "
                                "dropped (the filter restarts after each, as in detect)")
        data = data.drop(bad)
        lower, upper = lower[~bad], upper[~bad]
        if data.size == 0:
            raise CalibrationError("calibrate: no sample with a finite envelope")
    dl, dh = filter_bounds(data, lower, upper)
    x_f = filter_all(data, data.tau)
    outside = (x_f < dl) | (x_f > dh)
    fm = build_regression(model, data, opt.method)
    use = fm.use.copy()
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
    for sp in spans:
        where = (f"{sp.log}: outlier {sp.t_start:.3f}-{sp.t_end:.3f} s on "
                 f"{', '.join(sp.joints)} ({sp.score:.0f} sigma beyond the model, "
                 + ("outside" if sp.declared_exceeded else "inside") + " the declared envelope)")
        if opt.outliers == "exclude":
            warnings.append(f"{where}: excluded (a collision or contact? the calibrated "
                            "detector flags it; if it was free motion, calibrate with "
                            "--outliers keep)")
        else:
            warnings.append(f"{where}: kept (--outliers keep): [d] widened to contain it "
                            "(left out of level 2)")
    # level 2 never fits flagged rows (rows the declared box cannot explain would make it
    # infeasible); --outliers keep applies to level 1
    fit2 = use & ~excl
    fit_rows = use & ~excl if opt.outliers == "exclude" else use
    if not fit_rows.any():
        raise CalibrationError("calibrate: every sample was flagged as an outlier")
    quantities: list[Quantity] = []
    l2: Level2 | None = None
    new_cfg = cfg
    identifiable = fm.p > 0 and any(col.lo < col.hi for col in fm.columns)
    if opt.level == 2 and identifiable:
        terms = cfg.terms
        lo = np.array([a.lo + b.lo for a, b in zip(terms.coulomb_extra, terms.disturbance,
                                                   strict=True)])
        hi = np.array([a.hi + b.hi for a, b in zip(terms.coulomb_extra, terms.disturbance,
                                                   strict=True)])
        dec = filter_bounds(data, np.broadcast_to(lo, data.tau.shape).copy(),
                            np.broadcast_to(hi, data.tau.shape).copy())
        if not fit2.any():
            raise CalibrationError("calibrate: every sample was flagged as an outlier")
        l2 = level2(fm, fit2, theta, c, opt.margin, opt.noise, dec, cfg.joints)
        warnings.extend(l2.warnings)
        new_cfg, quantities = _apply_level2(cfg, fm, l2)
    elif opt.level == 2:
        warnings.append("level 2: the config declares no uncertain body parameter or "
                        "friction interval; only the disturbance is calibrated")
    new_model = build_model(new_cfg) if new_cfg is not cfg else model
    l1 = level1(new_model, data, fit_rows, opt.margin, opt.friction, opt.method)
    terms = new_cfg.terms
    new_terms = replace(terms, disturbance=tuple(_ival(*d) for d in l1.disturbance))
    for j, name in enumerate(cfg.joints):
        quantities.append(Quantity(f"disturbance.{name}", "N·m",
                                   (cfg.terms.disturbance[j].lo, cfg.terms.disturbance[j].hi),
                                   (float(l1.disturbance[j, 0]), float(l1.disturbance[j, 1]))))
    if opt.friction and l1.viscous is not None and l1.coulomb is not None:
        new_terms = replace(new_terms, viscous=tuple(_ival(*v) for v in l1.viscous),
                            coulomb=tuple(_ival(*v) for v in l1.coulomb))
        quantities = [q for q in quantities if not q.key.startswith("friction.")]
        for j, name in enumerate(cfg.joints):
            for kind, arr in (("viscous", l1.viscous), ("coulomb", l1.coulomb)):
                d = getattr(cfg.terms, kind)[j]
                quantities.append(Quantity(f"friction.{kind}.{name}",
                                           "N·m·s/rad" if kind == "viscous" else "N·m",
                                           (d.lo, d.hi), (float(arr[j, 0]), float(arr[j, 1]))))
    new_cfg = replace(new_cfg, terms=new_terms)
    return CalibrationResult(new_cfg, cfg, opt, data, int(fm.use.sum()),
                             int((use & excl).sum()) if opt.outliers == "exclude" else 0,
                             dropped,
                             spans, sigma.tolist(), quantities, l1, l2, identifiable,
                             time.perf_counter() - t0, warnings)
