"""The maximum of the COM-box quadratic (``exact._com_max``) against a 60-digit KKT
enumeration, on deliberately ill-conditioned negative-definite quadratics whose stationary
point lies inside the box (a review found under- and over-estimates there: the closed-form
value of a badly solved KKT system). Sound everywhere; exact where well conditioned."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest

from iacli import load_config
from iacli.dynamics import kernel
from iacli.dynamics.exact import _com_max
from iacli.dynamics.model import build_model

ROOT = Path(__file__).resolve().parents[1]


def _y_from(q: np.ndarray, b: np.ndarray, ym: float) -> np.ndarray:
    """Regressor row (10,) whose COM quadratic is ``ym + b.c + c^T q c``."""
    xx = 0.5 * (q[1, 1] + q[2, 2] - q[0, 0])
    yy = 0.5 * (q[0, 0] + q[2, 2] - q[1, 1])
    zz = 0.5 * (q[0, 0] + q[1, 1] - q[2, 2])
    return np.r_[ym, b, xx, -2 * q[0, 1], yy, -2 * q[0, 2], -2 * q[1, 2], zz]


def _mp_max(y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> mp.mpf:
    mp.mp.dps = 60
    v = [mp.mpf(float(x)) for x in y]
    xx, xy, yy, xz, yz, zz = v[4:10]
    q = mp.matrix([[yy + zz, -xy / 2, -xz / 2], [-xy / 2, xx + zz, -yz / 2],
                   [-xz / 2, -yz / 2, xx + yy]])
    h = v[1:4]
    lo_m = [mp.mpf(float(x)) for x in lo]
    hi_m = [mp.mpf(float(x)) for x in hi]

    def g(c: list[mp.mpf]) -> mp.mpf:
        return v[0] + sum(h[i] * c[i] for i in range(3)) + sum(
            c[i] * q[i, j] * c[j] for i in range(3) for j in range(3))

    best = -mp.inf
    free = [k for k in range(3) if hi[k] > lo[k]]
    for pat in itertools.product(*[("l", "h", "f") if k in free else ("l",) for k in range(3)]):
        fs = [k for k in range(3) if pat[k] == "f"]
        c = [lo_m[k] if pat[k] == "l" else hi_m[k] for k in range(3)]
        if fs:
            a = mp.matrix([[q[i, j] for j in fs] for i in fs])
            if max(mp.eigsy(a)[0]) >= 0:
                continue
            rhs = mp.matrix([-h[f] / 2 - sum(q[f, j] * c[j] for j in range(3) if j not in fs)
                             for f in fs])
            x = mp.lu_solve(a, rhs)
            if any(x[i] < lo_m[f] or x[i] > hi_m[f] for i, f in enumerate(fs)):
                continue
            for i, f in enumerate(fs):
                c[f] = x[i]
        best = max(best, g(c))
    return best


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_com_max_sound_on_ill_conditioned_quadratics(backend: str) -> None:
    """Both implementations: numpy's ``exact._com_max`` and the compiled kernel's."""
    cfg = load_config(ROOT / "configs" / "lwa4p_detect_paper.yaml")
    body0 = build_model(cfg).uncertain_bodies[0]
    rng = np.random.default_rng(5)
    under = exact_ok = well = 0
    for _ in range(120):
        lo, hi = np.full(3, -0.3), np.full(3, 0.3)
        two = rng.random() < 0.5
        k = int(rng.integers(3))
        if two:
            lo[k] = hi[k] = rng.uniform(-0.3, 0.3)
        body = replace(body0, com=np.stack([lo, hi], 1))
        cond = 10 ** rng.uniform(1, 9)
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        ev = -np.array([1.0, 1.0 / cond, 10 ** rng.uniform(-9, 0)]) * 10 ** rng.uniform(-3, 3)
        q = rot @ np.diag(ev) @ rot.T
        q = 0.5 * (q + q.T)
        xs = rng.uniform(-0.25, 0.25, 3)
        if two:
            xs[k] = lo[k]
        y = _y_from(q, -2 * q @ xs, float(rng.normal()) * abs(ev[0]))
        if backend == "numpy":
            up, dn = _com_max(body, y[:, None], True, True)
        else:
            bt = kernel.body_table([body])
            up, dn = [kernel._com_max(y, 1.0, bt, 0)], [kernel._com_max(y, -1.0, bt, 0)]
        scale = abs(y[0]) + np.abs(y[1:4]).sum() * 0.3 + np.abs(y[4:10]).sum() * 0.18
        for got, true in ((up[0], _mp_max(y, lo, hi)), (dn[0], _mp_max(-y, lo, hi))):
            err = float(mp.mpf(float(got)) - true) / scale
            under += err < -1e-14
            if np.abs(ev).max() / np.abs(ev).min() < 1e5:   # well conditioned: exact
                well += 1
                exact_ok += abs(err) < 1e-12
    assert under == 0
    assert exact_ok == well > 20


def test_compiled_com_max_exact_on_random_boxes() -> None:
    """The compiled per-coordinate screen + KKT against 60 digits on random quadratics
    (definite, indefinite, singular as real regressor rows can be) and boxes with 0-3
    uncertain axes: never below the maximum; exact to 1e-12 of the scale where ``Q`` is
    well conditioned (a singular ``Q`` may meet an ill-conditioned KKT system, whose
    sound centred-form fallback is not exact)."""
    cfg = load_config(ROOT / "configs" / "lwa4p_detect_paper.yaml")
    body0 = build_model(cfg).uncertain_bodies[0]
    rng = np.random.default_rng(9)
    exact = 0
    for case in range(300):
        lo = rng.uniform(-0.2, 0.1, 3)
        hi = lo + rng.uniform(0.0, 0.2, 3) * (rng.random(3) < 0.75)
        body = replace(body0, com=np.stack([lo, hi], 1))
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        ev = rng.normal(size=3) * 10 ** rng.uniform(-2, 2)
        if case % 3 == 0:
            ev[int(rng.integers(3))] = 0.0          # singular, as for a 1-axis motion
        q = rot @ np.diag(ev) @ rot.T
        q = 0.5 * (q + q.T)
        y = _y_from(q, rng.normal(size=3) * 10 ** rng.uniform(-2, 1), float(rng.normal()))
        bt = kernel.body_table([body])
        scale = abs(y[0]) + np.abs(y[1:4]).sum() * 0.3 + np.abs(y[4:10]).sum() * 0.1
        for sgn in (1.0, -1.0):
            got = kernel._com_max(y, sgn, bt, 0)
            err = float(mp.mpf(float(got)) - _mp_max(sgn * y, lo, hi)) / scale
            assert err >= -1e-14, (case, sgn, err)
            if np.abs(ev).min() > 1e-6 * np.abs(ev).max():
                assert err <= 1e-12, (case, sgn, err)
                exact += 1
    assert exact > 300
