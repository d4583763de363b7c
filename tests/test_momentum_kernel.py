"""The compiled momentum-form kernels against the numpy reference and pinocchio.

* rows and magnitude bounds equal :func:`iacli.dynamics.momentum.momentum_rows` (random
  chains with prismatic and fixed joints, and a branching tree);
* ``meps`` equals the mass-matrix-channel bound times ``eps`` and bounds ``|M e|`` for
  sampled parameters (box vertices included) and errors at the vertices of their box;
* ``beps`` bounds ``|beta(qd) - beta(qd - e)|`` likewise (pinocchio's Coriolis matrix) and
  is never looser than the numpy bound;
* the filtered-row extremes equal :func:`iacli.dynamics.exact.body_extremes`;
* splitting a block over threads changes nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from robots import random_chain_urdf, star_urdf, write_config
from test_engine import sample_params
from test_momentum import _chain_model, _pin_with

from iacli import load_config
from iacli.dynamics import momentum as mo
from iacli.dynamics import momentum_kernel as mk
from iacli.dynamics.exact import body_extremes, pi_absmax
from iacli.dynamics.model import RobotModel, build_model


def _star_model(tmp: Path) -> RobotModel:
    rng = np.random.default_rng(7)
    (tmp / "s.urdf").write_text(star_urdf(rng, 3))
    links = ("hub", "b0", "b2")
    data: dict[str, Any] = {"robot": {"urdf": str(tmp / "s.urdf")}, "uncertainty": {
        "links": {ln: {"mass": {"scale": [0.7, 1.3]}, "com": {"x": [-0.03, 0.03]},
                       "inertia": {"scale": [0.6, 1.4]}} for ln in links}}}
    return build_model(load_config(write_config(tmp, data, "star.yaml")))


def _flange_model(tmp: Path) -> RobotModel:
    """A payload with its COM at the origin of a fixed link that lies on the last joint's
    axis (a tool flange): moving the axes into that link frame cancels, the rounding
    bound must come from the terms (review of the link-frame rows)."""
    rs = np.random.default_rng(1)
    a = rs.normal(size=3)
    a /= np.linalg.norm(a)
    p = rs.uniform(0.1, 0.5) * a

    def f(v: np.ndarray) -> str:
        return " ".join(f"{x:.17g}" for x in v)

    lim = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
    (tmp / "f.urdf").write_text(f"""<?xml version="1.0"?>
<robot name="r"><link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
<axis xyz="0 1 0"/>{lim}</joint>
<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
<origin xyz="0.3 0 0.1" rpy="0.2 -0.4 0.7"/><axis xyz="{f(a)}"/>{lim}</joint>
<joint name="j3" type="fixed"><parent link="l2"/><child link="l3"/>
<origin xyz="{f(p)}" rpy="0.3 1.1 -0.5"/></joint></robot>""")
    data = {"robot": {"urdf": str(tmp / "f.urdf")},
            "uncertainty": {"payload": {"name": "pl", "link": "l3", "mass": [1.0, 2.0]}}}
    return build_model(load_config(write_config(tmp, data, "flange.yaml")))


@pytest.fixture(params=["chain", "prismatic", "star"])
def model(request: pytest.FixtureRequest, tmp_path: Path) -> RobotModel:
    if request.param == "chain":
        return _chain_model(tmp_path, 2)
    if request.param == "star":
        return _star_model(tmp_path)
    rng = np.random.default_rng(11)
    (tmp_path / "p.urdf").write_text(random_chain_urdf(rng, 5, prismatic_prob=0.5))
    data = {"robot": {"urdf": str(tmp_path / "p.urdf")}, "uncertainty": {"links": {
        "l3": {"mass": {"scale": [0.5, 1.5]}, "com": {"y": [-0.04, 0.04]}}}}}
    return build_model(load_config(write_config(tmp_path, data)))


def _motion(model: RobotModel, t: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-3, 3, (model.n, t)), rng.uniform(-2, 2, (model.n, t))


def test_flange_magnitudes_cover_the_terms(tmp_path: Path) -> None:
    test_rows_equal_the_numpy_reference(_flange_model(tmp_path))


def test_rows_equal_the_numpy_reference(model: RobotModel) -> None:
    q, qd = _motion(model, 40, 1)
    eps = np.linspace(0.01, 0.05, model.n)
    k = mk.rows(model, q, qd, eps)
    r = mo.momentum_rows(model, q, qd)

    def close(a: np.ndarray, b: np.ndarray) -> None:
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * (1 + np.abs(b).max()))

    close(k["p_rest"], r.p_rest)
    close(k["b_rest"], r.b_rest)
    # magnitude bounds (the rounding margins' scale) of two evaluation orders of the same
    # values (the kernel: the certain bodies' body force I v and its absolute twin, the
    # link-frame rows with the absolute twins of the moves; numpy: A(v) pi in the joint
    # frame, whose terms bound its rounding): never below numpy's (the flange, where the
    # moved axes cancel, is the case that matters), and not absurdly above
    for key, val in (("p_abs", k["p_rest"]), ("b_abs", k["b_rest"])):
        assert np.all(k[key] >= np.abs(val))
        ratio = k[key] / getattr(r, key)
        assert ratio.min() > 0.9 and ratio.max() < 100.0, (key, ratio.min(), ratio.max())
    for bi in range(len(model.uncertain_bodies)):
        close(k["p_ys"][bi], r.p_ys[bi].reshape(model.n * 10, -1))
        close(k["b_ys"][bi], r.b_ys[bi].reshape(model.n * 10, -1))
    mabs = mo.mass_matrix_abs(model, q)
    rotor = np.max(np.abs(model.joint_box.rotor), axis=1)
    close(k["meps"], np.einsum("rct,c->rt", mabs, eps) - rotor[:, None] * eps[:, None])
    # the kernel's bilinear bound moves the axes exactly: never looser than numpy's
    assert np.all(k["beps"] <= mo.beta_velocity_error(model, q, qd, eps) * (1 + 1e-12)
                  + 1e-15)
    # no velocity error: no error bound
    z = mk.rows(model, q, qd, np.zeros(model.n))
    assert not z["meps"].any() and not z["beps"].any()


def test_error_bounds_contain_pinocchio(model: RobotModel) -> None:
    rng = np.random.default_rng(5)
    n, t = model.n, 5
    q, qd = _motion(model, t, 2)
    eps = rng.uniform(0.01, 0.2, n)
    k = mk.rows(model, q, qd, eps)
    p = sample_params(model, rng, 8)          # vertices of the box among the samples
    worst_m = worst_b = 0.0
    for s in range(8):
        pm = _pin_with(model, p["pi"][s])
        data = pm.createData()
        for c in range(t):
            qq = model.to_pin_q(q[:, c])
            mm = pin.crba(pm, data, qq)
            mm = np.triu(mm) + np.triu(mm, 1).T

            def beta(v: np.ndarray) -> np.ndarray:
                return -pin.computeCoriolisMatrix(pm, data, qq, v).T @ v  # noqa: B023

            b0 = beta(qd[:, c])
            for _ in range(12):
                e = eps * rng.choice([-1.0, 1.0], n)        # vertices of the error box
                me = np.abs(mm @ e)
                be = np.abs(b0 - beta(qd[:, c] - e))
                worst_m = max(worst_m, float(np.max(me / np.maximum(k["meps"][:, c],
                                                                    1e-300))))
                big = be > 1e-12
                if big.any():
                    worst_b = max(worst_b, float(np.max(be[big] / k["beps"][big, c])))
    assert 0.05 < worst_m <= 1.0
    assert worst_b <= 1.0


def test_extremes_equal_body_extremes(model: RobotModel) -> None:
    rng = np.random.default_rng(9)
    n, t = model.n, 64
    bodies = model.uncertain_bodies
    anc = mk.ancestors(model)
    y = np.zeros((t, 3 + 10 * n * len(bodies)))
    offs = [3 + 10 * n * bi for bi in range(len(bodies))]
    for bi, b in enumerate(bodies):
        for i in range(n):
            if anc[b.joint, i]:
                y[:, offs[bi] + 10 * i: offs[bi] + 10 * i + 10] = rng.normal(size=(t, 10))
    pinom = np.array([b.pi_link(b.mass_nom, b.com_nom, b.ic_nom) for b in bodies])
    absmax = np.array([pi_absmax(b) for b in bodies])
    up, lo, nom, mag = (np.zeros((n, t)) for _ in range(4))
    mk.rigid_extremes(model, np.ascontiguousarray(y.T), offs, pinom, absmax, up, lo, nom, mag,
                      threads=2)
    e_up, e_lo, e_nom, e_mag = (np.zeros((n, t)) for _ in range(4))
    for bi, b in enumerate(bodies):
        yb = y[:, offs[bi]: offs[bi] + 10 * n].reshape(t, n, 10).transpose(2, 1, 0)
        ex = body_extremes(b, np.ascontiguousarray(yb).reshape(10, n * t))
        e_up += ex.upper.reshape(n, t)
        e_lo += ex.lower.reshape(n, t)
        e_nom += np.einsum("pit,p->it", yb, pinom[bi])
        e_mag += np.einsum("pit,p->it", np.abs(yb), absmax[bi])
    for a, b in ((up, e_up), (lo, e_lo), (nom, e_nom), (mag, e_mag)):
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12)
    assert np.all(up >= nom - 1e-12) and np.all(lo <= nom + 1e-12)


def test_threads_change_nothing(model: RobotModel) -> None:
    q, qd = _motion(model, 5000, 3)
    eps = np.full(model.n, 0.02)
    one = mk.rows(model, q, qd, eps, threads=1)
    two = mk.rows(model, q, qd, eps, threads=2)
    for key, val in one.items():
        assert np.array_equal(val, two[key]), key


def _box_points(b: Any, rng: np.random.Generator, size: int) -> np.ndarray:
    """(size, 10) link-frame parameter vectors of body ``b``'s box: every vertex of the
    mass x COM x inertia-scale box, then uniform points."""
    import itertools

    out = []
    scales = ((b.inertia_scale.lo, b.inertia_scale.hi) if b.inertia_scale is not None
              else (None,))
    for m, cx, cy, cz, s in itertools.product((b.mass.lo, b.mass.hi), *b.com, scales):
        ic = b.ic_ref * s if s is not None else b.ic_box[:, 0]
        out.append(b.pi_link(m, np.array([cx, cy, cz]), ic))
    for _ in range(size):
        m = rng.uniform(b.mass.lo, b.mass.hi)
        c = rng.uniform(b.com[:, 0], b.com[:, 1])
        ic = (b.ic_ref * rng.uniform(b.inertia_scale.lo, b.inertia_scale.hi)
              if b.inertia_scale is not None else rng.uniform(b.ic_box[:, 0], b.ic_box[:, 1]))
        out.append(b.pi_link(m, c, ic))
    return np.array(out)


def test_extremes_of_real_filtered_rows_contain_the_box(model: RobotModel) -> None:
    """Rows as the detector filters them (structured, unlike random rows: degenerate KKT
    systems occur): every sampled box point, vertices included, lies within the compiled
    bounds, which are never looser than numpy's body_extremes (whose centred-form fallback
    on ill-conditioned systems is looser)."""
    from iacli.config import FilterSpec
    from iacli.detection.momentum import RecursiveFilter

    rng = np.random.default_rng(12)
    t = np.arange(400) * 0.002
    w = rng.uniform(0.5, 2.0, model.n)
    q = np.sin(w[:, None] * t) * 1.2
    qd = np.cos(w[:, None] * t) * 1.2 * w[:, None]
    k = mk.rows(model, q, qd, np.zeros(model.n))
    filt = RecursiveFilter(FilterSpec(kind="lowpass", order=1, cutoff_hz=5.0), 500.0)
    n = model.n
    bodies = model.uncertain_bodies
    step = np.concatenate([k["p_ys"][bi][:, 1:] - k["p_ys"][bi][:, :-1]
                           + 0.5 * (k["b_ys"][bi][:, 1:] + k["b_ys"][bi][:, :-1])
                           for bi in range(len(bodies))], axis=0)
    y, _ = filt.apply(step.T, None)
    tt = y.shape[0]
    offs = [10 * n * bi for bi in range(len(bodies))]
    pinom = np.array([b.pi_link(b.mass_nom, b.com_nom, b.ic_nom) for b in bodies])
    absmax = np.array([pi_absmax(b) for b in bodies])
    up, lo, nom, mag = (np.zeros((n, tt)) for _ in range(4))
    mk.rigid_extremes(model, np.ascontiguousarray(y.T), offs, pinom, absmax, up, lo, nom, mag)
    np_up, np_lo = np.zeros((n, tt)), np.zeros((n, tt))
    vals = np.zeros((n, tt))
    tol = 1e-9 * (1.0 + mag)
    for bi, b in enumerate(bodies):
        yb = y[:, offs[bi]: offs[bi] + 10 * n].reshape(tt, n, 10)
        ex = body_extremes(b, np.ascontiguousarray(yb.transpose(2, 1, 0)).reshape(10, n * tt))
        np_up += ex.upper.reshape(n, tt)
        np_lo += ex.lower.reshape(n, tt)
        pts = _box_points(b, rng, 24)
        vb = np.einsum("tip,sp->sit", yb, pts)          # (points, n, T)
        # each body's own range first (its points with the others at nominal) ...
        others = nom - np.einsum("tip,p->it", yb, pinom[bi])
        assert np.all(vb + others <= up + tol) and np.all(vb + others >= lo - tol)
        vals += vb[rng.integers(len(pts))]
    # ... then one random point of every body at once
    assert np.all(vals <= up + tol) and np.all(vals >= lo - tol)
    assert np.all(up <= np_up + tol) and np.all(lo >= np_lo - tol)
