"""The compiled exact kernel (iacli.dynamics.kernel) against the numpy implementation.

Both run the same algorithm (the kernel's docstring lists its three exact shortcuts), so
on every configuration the bounds agree to rounding, and so do the attaining vertex codes
and the exact-row masks. Soundness and exactness of the default (compiled) backend are
tested against pinocchio in tests/test_engine.py; the quadratic maxima against 60 digits
in tests/test_com_box.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from robots import pick, random_motion, star_urdf, write_config
from test_engine import _configs, chain_config, sample_params, true_torques

from iacli import load_config
from iacli.dynamics.exact import ExactResult, exact_bounds, exact_witnesses
from iacli.dynamics.model import RobotModel, build_model
from iacli.errors import ModelError


def _compare(model: RobotModel, q: np.ndarray, qd: np.ndarray, lo: np.ndarray,
             hi: np.ndarray, tol: float) -> tuple[ExactResult, ExactResult, np.ndarray]:
    """Compiled vs numpy: equal to rounding, or the compiled bound tighter. Returns both
    results and the (n, T) mask of rows where they agree to rounding.

    Tighter happens where the numpy code meets an ill-conditioned KKT system and falls
    back to the (sound, looser) centred form, while the compiled screen has fixed a
    monotone coordinate first, or skipped the pattern as not negative definite, and
    solved exactly (the tighter values are attained: test_engine's witness tests).
    """
    a = exact_bounds(model, q, qd, lo, hi, qdd_tol=tol, backend="numpy")
    b = exact_bounds(model, q, qd, lo, hi, qdd_tol=tol, backend="compiled")
    scale = np.abs(a.upper) + np.abs(a.lower) + (a.upper - a.lower) + 1e-6
    close_lo = np.abs(a.lower - b.lower) <= 1e-11 * scale
    close_up = np.abs(a.upper - b.upper) <= 1e-11 * scale
    assert np.all(close_lo | (b.lower > a.lower)), "compiled lower bound below numpy's"
    assert np.all(close_up | (b.upper < a.upper)), "compiled upper bound above numpy's"
    close = close_lo & close_up
    assert np.all(np.abs(a.nominal - b.nominal)[close] <= 1e-11 * scale[close])
    assert b.qdd_joints == a.qdd_joints
    assert np.array_equal(a.exact_rows[close], b.exact_rows[close])
    # vertex codes: equal, but for near-ties between two vertices that rounding can order
    # differently (the attained value is what matters)
    for name in ("vertex_upper", "vertex_lower"):
        assert np.mean(getattr(a, name)[close] != getattr(b, name)[close]) <= 1e-3, name
    assert b.lower.dtype == np.float64 and b.lower.flags.c_contiguous
    return a, b, close


def _check_tighter(model: RobotModel, q: np.ndarray, qd: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray, b: ExactResult, close: np.ndarray, rng: np.random.Generator
                   ) -> int:
    """Where the compiled bounds are tighter than numpy's: they are attained (the
    witness parameters reproduce them; needs ``b`` from ``qdd_tol=0``) and contain
    pinocchio's torque for sampled parameters and accelerations (box vertices included).
    Returns the number of samples checked."""
    samples = np.flatnonzero(~close.all(axis=0))[:12]
    for s in samples:
        wit = exact_witnesses(model, q[:, s], qd[:, s], lo[:, s], hi[:, s])
        scale = abs(b.upper[:, s]).max() + abs(b.lower[:, s]).max() + 1e-6
        for w in wit:
            bound = (b.upper if w.upper else b.lower)[w.joint, s]
            assert abs(w.value - bound) <= 1e-9 * scale
        p = sample_params(model, rng, 300)
        # exact_bounds takes the final qdd box (torque_envelope adds acceleration_error)
        for qv in pick(rng, lo[:, s], hi[:, s], 4, vertex_frac=0.75):
            tau = true_torques(model, q[:, s], qd[:, s], qv, p)
            assert np.all(tau >= b.lower[:, s]) and np.all(tau <= b.upper[:, s])
    return len(samples)


@pytest.mark.parametrize("name", ["lwa4p_payload", "lwa4p_detect_paper", "chain"])
@pytest.mark.parametrize("interval", [False, True])
def test_kernel_matches_numpy(tmp_path: Path, name: str, interval: bool) -> None:
    model = build_model(load_config(_configs(tmp_path)[name]))
    rng = np.random.default_rng(11)
    q, qd, qdd = (a.T.copy() for a in random_motion(rng, 600, model.n, qd_zero_frac=0.1))
    if interval:
        lo = qdd - rng.uniform(0.0, 0.6, qdd.shape)
        hi = qdd + rng.uniform(0.0, 0.6, qdd.shape)
        hi[:, ::7] = lo[:, ::7]         # some point accelerations among interval ones
        for tol in (0.01, 0.0, 0.2):
            close = _compare(model, q, qd, lo, hi, tol)[2]
            assert np.mean(close) >= 0.9
    else:
        close = _compare(model, q, qd, qdd, qdd, 0.01)[2]
        assert np.mean(close) >= 0.9
        b = _compare(model, q, qd, qdd, qdd, 0.0)[1]
        _check_tighter(model, q, qd, qdd, qdd, b, close, rng)


def test_kernel_matches_numpy_on_varied_chains(tmp_path: Path) -> None:
    """Random chains (mixed, unaligned and prismatic axes, fixed joints): bodies on
    different joints, a COM box with 0, 1, 2 or 3 uncertain axes, inertia scale and
    entry boxes, a payload; qdd uncertain on a subset of joints."""
    rng = np.random.default_rng(2)
    tighter = checked = 0
    for seed in range(4):
        axes = [("x", "y", "z")[k] for k in range(3) if rng.random() < 0.6]
        com = {a: [-0.03, 0.04] for a in axes}
        cfg = chain_config(
            tmp_path, 40 + seed, n=int(rng.integers(3, 7)),
            motors={"rotor_inertia": {"all": [0.05, 0.2]}},
            friction={"viscous": {"all": [0.1, 0.4]}, "coulomb": {"all": [0.0, 0.5]}},
            acceleration_error={"all": [-0.1 * seed, 0.1 * seed]},
            uncertainty={
                "links": {"l1": {"mass": {"scale": [0.7, 1.6]}, "com": com,
                                 "inertia": {"scale": [0.5, 1.5]}}},
                "payload": {"link": "l3", "mass": [0.0, 1.5],
                            "com": {"z": [0.0, 0.08]},
                            "inertia": {"ixx": [0, 0.01], "iyy": [0, 0.01],
                                        "izz": [0, 0.02], "ixz": [-0.001, 0.001]}},
            })
        model = build_model(load_config(cfg))
        assert len(model.uncertain_bodies) == 2
        q, qd, qdd = (a.T.copy() for a in random_motion(rng, 300, model.n))
        r = np.zeros_like(qdd)
        r[rng.random(model.n) < 0.6] = 0.3
        _compare(model, q, qd, qdd - r, qdd + r, 0.01)
        _, b, close = _compare(model, q, qd, qdd - r, qdd + r, 0.0)
        tighter += int(np.sum(~close))
        checked += _check_tighter(model, q, qd, qdd - r, qdd + r, b, close, rng)
    assert tighter > 0 and checked > 0     # the case this test is about did occur


def test_kernel_without_uncertain_bodies(tmp_path: Path) -> None:
    model = build_model(load_config(_configs(tmp_path)["lwa4p_detect_paper"])).nominal_model()
    assert not model.uncertain_bodies
    rng = np.random.default_rng(4)
    q, qd, qdd = (a.T.copy() for a in random_motion(rng, 100, model.n))
    _compare(model, q, qd, qdd, qdd, 0.01)
    _compare(model, q, qd, qdd - 0.2, qdd + 0.2, 0.01)


def test_unknown_backend_is_refused(tmp_path: Path) -> None:
    model = build_model(load_config(_configs(tmp_path)["lwa4p_payload"]))
    z = np.zeros((model.n, 2))
    with pytest.raises(ValueError, match="backend"):
        exact_bounds(model, z, z, z, z, backend="fortran")


def _star(tmp: Path, branches: int, rotor: float = 0.1) -> RobotModel:
    (tmp / "star.urdf").write_text(star_urdf(np.random.default_rng(0), branches),
                                   encoding="utf-8")
    cfg = write_config(tmp, {"robot": {"urdf": "star.urdf"},
                             "motors": {"rotor_inertia": {"all": rotor}},
                             "uncertainty": {"links": {"b0": {"mass": [0.5, 2.0],
                                                              "com": {"x": [0, 0.05]}}}}},
                       f"star{branches}.yaml")
    return build_model(load_config(cfg))


def test_structural_zeros_of_the_mass_matrix_are_not_ambiguous(tmp_path: Path) -> None:
    """Between two arms of a tree M_ij is exactly 0: its sign must not count as ambiguous
    (a rotor-sized safety on every row made each such row inexact and, with qdd_tol=0,
    enumerated 2^(arms) no-op vertices)."""
    model = _star(tmp_path, 8)
    rng = np.random.default_rng(1)
    q, qd, qdd = (a.T.copy() for a in random_motion(rng, 40, model.n))
    _, b, close = _compare(model, q, qd, qdd - 0.3, qdd + 0.3, 0.01)
    assert close.all()
    arms = [i for i, name in enumerate(model.chain.names) if name not in ("j0", "jb0")]
    assert b.exact_rows[arms].all()


def test_vertex_search_is_capped_and_stays_sound(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """qdd_tol=0 with the enumeration capped (MAX_ENUM, lowered here to 1 so the cap bites
    on a 6-joint chain): rows with more ambiguous coordinates enumerate the largest and
    keep the sound gap bound of the others (not exact); both backends agree; pinocchio's
    torques for sampled parameters and accelerations (vertices included) stay inside."""
    import iacli.dynamics.exact as ex

    model = build_model(load_config(_configs(tmp_path)["chain"]))
    rng = np.random.default_rng(5)
    q, qd, qdd = (a.T.copy() for a in random_motion(rng, 40, model.n))
    lo, hi = qdd - 0.5, qdd + 0.5
    full = {k: exact_bounds(model, q, qd, lo, hi, qdd_tol=0.0, backend=k)
            for k in ("numpy", "compiled")}
    assert full["compiled"].exact_rows.all()
    monkeypatch.setattr(ex, "MAX_ENUM", 1)
    a, b, close = _compare(model, q, qd, lo, hi, 0.0)
    assert close.mean() > 0.97
    capped = ~b.exact_rows
    assert 0 < capped.mean() < 1
    # capped rows: sound relaxations of the exact bounds; the others unchanged
    for got, ref in ((a, full["numpy"]), (b, full["compiled"])):
        assert np.all(got.upper >= ref.upper - 1e-9) and np.all(got.lower <= ref.lower + 1e-9)
        assert not np.any((got.upper > ref.upper + 1e-9) & got.exact_rows)
    for s in np.flatnonzero(capped.any(axis=0))[:4]:
        p = sample_params(model, rng, 200)
        for qv in pick(rng, lo[:, s], hi[:, s], 6, vertex_frac=0.8):
            tau = true_torques(model, q[:, s], qd[:, s], qv, p)
            assert np.all(tau >= b.lower[:, s]) and np.all(tau <= b.upper[:, s])


def test_too_many_uncertain_accelerations_are_refused(tmp_path: Path) -> None:
    model = _star(tmp_path, 63, rotor=0.0)
    z = np.zeros((model.n, 1))
    with pytest.raises(ModelError, match="at most 62"):
        exact_bounds(model, z, z, z - 0.1, z + 0.1)
    exact_bounds(model, z, z, z, z)     # point accelerations: fine


def test_pack_follows_in_place_changes(tmp_path: Path) -> None:
    """The packed copy of a model is rebuilt when its arrays are changed in place."""
    model = build_model(load_config(_configs(tmp_path)["lwa4p_detect_paper"]))
    rng = np.random.default_rng(2)
    q, qd, qdd = (a.T.copy() for a in random_motion(rng, 20, model.n))
    exact_bounds(model, q, qd, qdd, qdd)
    model.uncertain_bodies[0].com[0, 1] += 0.05
    _compare(model, q, qd, qdd, qdd, 0.01)
