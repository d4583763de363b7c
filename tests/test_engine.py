"""The envelope engine against pinocchio: point boxes, containment, exactness."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from robots import LWA4P_URDF, ROOT, pick, random_chain_urdf, random_motion, write_config

from iacli import load_config, torque_envelope
from iacli.dynamics.exact import exact_witnesses
from iacli.dynamics.model import RobotModel, build_model
from iacli.dynamics.spatial import barycentric_to_pi

# --------------------------------------------------------------------------- helpers


def sample_params(model: RobotModel, rng: np.random.Generator, size: int) -> dict[str, Any]:
    """``size`` parameter vectors of the box (half at random vertices): per-joint body
    parameters (size, n, 10) in joint frames and joint terms (size, n)."""
    n = model.n
    full = np.broadcast_to(model.rest_pi(), (size, n, 10)).copy()
    for b in model.uncertain_bodies:
        m = pick(rng, np.array(b.mass.lo), np.array(b.mass.hi), size)
        c = pick(rng, b.com[:, 0], b.com[:, 1], size)
        if b.ic_box is None:
            assert b.inertia_scale is not None
            s = pick(rng, np.array(b.inertia_scale.lo), np.array(b.inertia_scale.hi), size)
            ic = s[:, None] * b.ic_ref
        else:
            ic = pick(rng, b.ic_box[:, 0], b.ic_box[:, 1], size)
        pil = np.stack([barycentric_to_pi(m[k], c[k], ic[k]) for k in range(size)])
        full[:, b.joint] += pil @ b.tmat.T
    jb = model.joint_box
    out: dict[str, Any] = {"pi": full}
    for key in ("rotor", "viscous", "coulomb", "coulomb_extra", "band", "disturbance"):
        a = getattr(jb, key)
        out[key] = pick(rng, a[:, 0], a[:, 1], size)
    return out


def joint_terms(p: dict[str, Any], qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """(size, n) rotor + viscous + Coulomb (eq. 21) + disturbance for one sample."""
    return (p["rotor"] * qdd + p["viscous"] * qd + p["coulomb"] * np.sign(qd - p["band"])
            + p["coulomb_extra"] + p["disturbance"])


def true_torques(model: RobotModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                 p: dict[str, Any]) -> np.ndarray:
    """(size, n) torques of every parameter vector through pinocchio's regressor."""
    pm = model.pin_model
    y = pin.computeJointTorqueRegressor(pm, pm.createData(), model.to_pin_q(q), qd, qdd)
    rigid = p["pi"].reshape(p["pi"].shape[0], -1) @ np.asarray(y).T
    return np.asarray(rigid + joint_terms(p, qd, qdd))


def rnea_torque(model: RobotModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                pi: np.ndarray, rotor: np.ndarray) -> np.ndarray:
    """Rigid body + rotor torque through ``pinocchio.rnea`` with the given parameters."""
    pm = model.pin_model.copy()
    for j in range(model.n):
        pm.inertias[j + 1] = pin.Inertia.FromDynamicParameters(pi[j])
    pm.armature = np.asarray(rotor, dtype=float)
    return np.asarray(pin.rnea(pm, pm.createData(), model.to_pin_q(q), qd, qdd))


def lwa_config(tmp: Path, **extra: Any) -> Path:
    data: dict[str, Any] = {"robot": {"urdf": str(LWA4P_URDF)}}
    data.update(extra)
    return write_config(tmp, data)


EXACT_TERMS = {
    "motors": {"rotor_inertia": {"all": 0.3, "arm_1_joint": 0.691}},
    "friction": {"viscous": {"all": 2.0, "arm_2_joint": 15.7}, "coulomb": {"all": 1.5}},
}


def chain_config(tmp: Path, seed: int, n: int = 6, **extra: Any) -> Path:
    rng = np.random.default_rng(seed)
    urdf = tmp / f"chain{seed}.urdf"
    urdf.write_text(random_chain_urdf(rng, n), encoding="utf-8")
    data: dict[str, Any] = {"robot": {"urdf": urdf.name, "gravity": [0.3, -1.0, -9.81]}}
    data.update(extra)
    return write_config(tmp, data, f"chain{seed}.yaml")


def to_model_order(model: RobotModel, a: np.ndarray) -> np.ndarray:
    return a[:, np.argsort(model.perm)]


# --------------------------------------------------------------------------- point box


@pytest.mark.parametrize("method", ["exact", "exact/numpy", "ianea"])
@pytest.mark.parametrize("which", ["lwa4p", "chain1", "chain2", "chain3", "chain_locked"])
def test_point_box_reproduces_pinocchio(tmp_path: Path, which: str, method: str) -> None:
    """No uncertainty: lower == upper == nominal == rnea + rotor + friction (1e-9)."""
    terms = {"motors": {"rotor_inertia": {"all": 0.25}},
             "friction": {"viscous": {"all": 1.3}, "coulomb": {"all": 0.7}}}
    if which == "lwa4p":
        path = lwa_config(tmp_path, **EXACT_TERMS)
    elif which == "chain_locked":
        path = chain_config(tmp_path, 7, n=7, **terms)
        info = load_config(path).urdf_info
        movable = info.movable_joints
        extra = {"robot": {"urdf": "chain7.urdf", "joints": movable[1::2][::-1],
                           "locked": {movable[0]: 0.4, movable[2]: -1.1}},
                 **terms}
        path = write_config(tmp_path, extra, "locked.yaml")
    else:
        path = chain_config(tmp_path, int(which[-1]), n=6, **terms)
    cfg = load_config(path)
    model = build_model(cfg)
    rng = np.random.default_rng(11)
    q, qd, qdd = random_motion(rng, 200, model.n)
    name, _, backend = method.partition("/")
    env = torque_envelope(model, q, qd, qdd, method=name,  # type: ignore[arg-type]
                          backend=backend or "compiled")
    jb = model.joint_box
    rotor = jb.rotor[:, 0]
    qm, qdm, qddm = (to_model_order(model, a) for a in (q, qd, qdd))
    worst = 0.0
    for t in range(len(q)):
        ref = rnea_torque(model, qm[t], qdm[t], qddm[t], model.nominal_pi(), rotor)
        ref = ref + jb.viscous[:, 0] * qdm[t] + jb.coulomb[:, 0] * np.sign(qdm[t])
        for arr in (env.lower, env.upper, env.nominal):
            got = to_model_order(model, arr)[t]
            worst = max(worst, float(np.max(np.abs(got - ref) / np.maximum(1.0, np.abs(ref)))))
    assert worst < 1e-9, worst
    if which == "chain_locked":
        # the reduced model equals the full model with locked joints held still
        full = pin.buildModelFromUrdf(str(cfg.robot.urdf))
        full.armature = np.zeros(full.nv)
        names = [full.names[i] for i in range(1, full.njoints)]
        locked = dict(cfg.robot.locked)
        t = 3
        qf = np.zeros(full.nq)
        vf = np.zeros(full.nv)
        af = np.zeros(full.nv)
        for i, nm in enumerate(names):
            jm = full.joints[i + 1]
            val = locked[nm] if nm in locked else q[t, cfg.joints.index(nm)]
            if jm.nq == 2:
                qf[jm.idx_q], qf[jm.idx_q + 1] = np.cos(val), np.sin(val)
            else:
                qf[jm.idx_q] = val
            if nm in cfg.joints:
                k = cfg.joints.index(nm)
                vf[jm.idx_v], af[jm.idx_v] = qd[t, k], qdd[t, k]
        tau_full = pin.rnea(full, full.createData(), qf, vf, af)
        for k, nm in enumerate(cfg.joints):
            i = names.index(nm)
            ref = (tau_full[full.joints[i + 1].idx_v] + 0.25 * qdd[t, k] + 1.3 * qd[t, k]
                   + 0.7 * np.sign(qd[t, k]))
            assert abs(env.nominal[t, k] - ref) < 1e-9 * max(1.0, abs(ref))


def test_inertia_bookkeeping_matches_pinocchio(tmp_path: Path) -> None:
    """Links merged through fixed joints: our per-link sum equals pinocchio's inertias."""
    for seed in range(5):
        model = build_model(load_config(chain_config(tmp_path, 20 + seed, n=5)))
        for j in range(model.n):
            theirs = model.pin_model.inertias[j + 1].toDynamicParameters()
            assert np.allclose(model.nominal_pi()[j], theirs, rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------- containment


def _configs(tmp: Path) -> dict[str, Path]:
    chain = chain_config(
        tmp, 5, n=6,
        motors={"rotor_inertia": {"all": [0.1, 0.3]}},
        friction={"viscous": {"all": [0.5, 2.0]}, "coulomb": {"all": [0.2, 1.0]},
                  "coulomb_extra": {"all": [-0.1, 0.2]},
                  "zero_velocity_band": {"all": [-0.05, 0.05]}},
        disturbance={"all": [-0.3, 0.5]},
        uncertainty={
            # l3 hangs on a fixed joint: its box lives in a frame offset from the joint
            "links": {"l3": {"mass": {"scale": [0.8, 1.5]},
                             "com": {"x": [-0.03, 0.02], "y": [-0.02, 0.04], "z": [0, 0.05]},
                             "inertia": {"scale": [0.5, 2.0]}},
                      "l7": {"mass": [0.5, 2.5], "com": {"y": [-0.05, 0.05]},
                             "inertia": {"ixx": [0.001, 0.02], "iyy": [0.002, 0.01],
                                         "izz": [0.001, 0.03], "ixy": [-0.002, 0.002]}}},
            "payload": {"link": "l8", "mass": [0.0, 2.0],
                        "com": {"x": [-0.05, 0.05], "y": [-0.05, 0.05], "z": [0.0, 0.1]},
                        "inertia": {"ixx": [0, 0.01], "iyy": [0, 0.01], "izz": [0, 0.02]}},
        })
    return {
        "lwa4p_payload": ROOT / "configs" / "lwa4p_payload.yaml",
        "lwa4p_detect_paper": ROOT / "configs" / "lwa4p_detect_paper.yaml",
        "chain": chain,
    }


@pytest.mark.parametrize("interval_qdd", [False, True])
@pytest.mark.parametrize("name", ["lwa4p_payload", "lwa4p_detect_paper", "chain"])
def test_containment(tmp_path: Path, name: str, interval_qdd: bool) -> None:
    """>= 1e5 sampled parameter vectors (half at box vertices): 0 torques outside, for
    both methods; with interval qdd the true acceleration is sampled in its box too."""
    model = build_model(load_config(_configs(tmp_path)[name]))
    n = model.n
    rng = np.random.default_rng(3)
    n_samples, n_qdd, n_par = 40, 6, 450
    q, qd, qdd = random_motion(rng, n_samples, n, qd_zero_frac=0.15)
    err = model.joint_box.accel_error
    if interval_qdd:
        lo = qdd - rng.uniform(0, 0.5, qdd.shape)
        hi = qdd + rng.uniform(0, 0.5, qdd.shape)
    else:
        lo = hi = qdd
    # both backends of the exact method (compiled kernel, numpy reference) and IANEA
    envs = {m: torque_envelope(model, q, qd, (lo, hi),  # type: ignore[arg-type]
                               method=m.partition("/")[0],
                               backend=m.partition("/")[2] or "compiled")
            for m in ("exact", "exact/numpy", "ianea")}
    inv = np.argsort(model.perm)
    checked = 0
    misses = {m: 0 for m in envs}
    for t in range(n_samples):
        qm, qdm = q[t, inv], qd[t, inv]
        lo_m = lo[t, inv] + err[:, 0]
        hi_m = hi[t, inv] + err[:, 1]
        for qv in pick(rng, lo_m, hi_m, n_qdd, vertex_frac=0.7):
            p = sample_params(model, rng, n_par)
            tau = true_torques(model, qm, qdm, qv, p)[:, model.perm]
            checked += n_par
            for m, env in envs.items():
                misses[m] += int(np.sum((tau < env.lower[t]) | (tau > env.upper[t])))
    assert checked >= 1e5
    assert misses == {"exact": 0, "exact/numpy": 0, "ianea": 0}
    # the exact envelope is inside the IANEA one (up to the interval-qdd tolerance: a bound
    # may exceed the exact one by 1 % of the envelope width)
    slack = 0.01 * (envs["exact"].upper - envs["exact"].lower) + 1e-9
    assert np.all(envs["ianea"].lower <= envs["exact"].lower + slack)
    assert np.all(envs["ianea"].upper >= envs["exact"].upper - slack)


def test_regressor_truth_matches_rnea(tmp_path: Path) -> None:
    """The containment tests' ground truth (pinocchio's regressor) equals pinocchio.rnea
    with the sampled inertias and rotor inertia set on the model."""
    model = build_model(load_config(_configs(tmp_path)["chain"]))
    rng = np.random.default_rng(5)
    q, qd, qdd = random_motion(rng, 5, model.n)
    p = sample_params(model, rng, 40)
    for t in range(5):
        tau = true_torques(model, q[t], qd[t], qdd[t], p)
        for k in range(40):
            ref = rnea_torque(model, q[t], qd[t], qdd[t], p["pi"][k], p["rotor"][k])
            ref = ref + (p["viscous"][k] * qd[t] + p["coulomb"][k] * np.sign(qd[t] - p["band"][k])
                         + p["coulomb_extra"][k] + p["disturbance"][k])
            assert np.allclose(tau[k], ref, rtol=1e-10, atol=1e-10)


# --------------------------------------------------------------------------- exactness


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
@pytest.mark.parametrize("interval_qdd", [False, True])
@pytest.mark.parametrize("name", ["lwa4p_payload", "lwa4p_detect_paper", "chain"])
def test_exact_bounds_are_attained(tmp_path: Path, name: str, interval_qdd: bool,
                                   backend: str) -> None:
    """The arg-max / arg-min parameters (inside the box) reproduce every bound through
    pinocchio.rnea to 1e-8."""
    model = build_model(load_config(_configs(tmp_path)[name]))
    n = model.n
    jb = model.joint_box
    rng = np.random.default_rng(8)
    q, qd, qdd = random_motion(rng, 12, n, qd_zero_frac=0.2)
    worst = 0.0
    for t in range(len(q)):
        lo = qdd[t] - (rng.uniform(0, 0.5, n) if interval_qdd else 0.0)
        hi = qdd[t] + (rng.uniform(0, 0.5, n) if interval_qdd else 0.0)
        lo_e, hi_e = lo + jb.accel_error[:, 0], hi + jb.accel_error[:, 1]
        env = torque_envelope(model, q[t][None, model.perm], qd[t][None, model.perm],
                              (lo[None, model.perm], hi[None, model.perm]), qdd_tol=0.0,
                              backend=backend)
        bound_up = to_model_order(model, env.upper)[0]
        bound_lo = to_model_order(model, env.lower)[0]
        for w in exact_witnesses(model, q[t], qd[t], lo_e, hi_e, backend=backend):
            assert np.all(w.qdd >= lo_e - 1e-12) and np.all(w.qdd <= hi_e + 1e-12)
            pi = model.rest_pi()
            for b in model.uncertain_bodies:
                m, c, ic = w.bodies[b.name]
                assert b.mass.lo <= m <= b.mass.hi
                assert np.all(c >= b.com[:, 0] - 1e-15) and np.all(c <= b.com[:, 1] + 1e-15)
                pi[b.joint] += b.tmat @ barycentric_to_pi(m, c, ic)
            i = w.joint
            assert jb.rotor[i, 0] <= w.rotor <= jb.rotor[i, 1]
            assert jb.viscous[i, 0] <= w.viscous <= jb.viscous[i, 1]
            tau = rnea_torque(model, q[t], qd[t], w.qdd, pi, np.zeros(n))[i]
            tau += w.rotor * w.qdd[i] + w.viscous * qd[t, i] + w.friction + w.disturbance
            bound = bound_up[i] if w.upper else bound_lo[i]
            worst = max(worst, abs(tau - w.value), abs(tau - bound))
    assert worst < 1e-8, worst


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
@pytest.mark.parametrize("name", ["lwa4p_payload", "lwa4p_detect_paper", "chain"])
def test_interval_qdd_tolerance(tmp_path: Path, name: str, backend: str) -> None:
    """Default interval-qdd bounds: never inside the exact ones, at most 1 % of the width
    outside them; rows reported exact are exact."""
    from iacli.dynamics.exact import exact_bounds

    model = build_model(load_config(_configs(tmp_path)[name]))
    rng = np.random.default_rng(13)
    q, qd, qdd = (a.T for a in random_motion(rng, 300, model.n, qd_zero_frac=0.1))
    lo = qdd - rng.uniform(0, 0.5, qdd.shape)
    hi = qdd + rng.uniform(0, 0.5, qdd.shape)
    exact = exact_bounds(model, q, qd, lo, hi, qdd_tol=0.0, backend=backend)
    tol = exact_bounds(model, q, qd, lo, hi, qdd_tol=0.01, backend=backend)
    width = exact.upper - exact.lower
    gap_up = (tol.upper - exact.upper) / width
    gap_lo = (exact.lower - tol.lower) / width
    assert gap_up.min() >= -1e-12 and gap_lo.min() >= -1e-12
    assert max(gap_up.max(), gap_lo.max()) <= 0.01 * (1 + 1e-9)
    assert np.allclose(tol.upper[tol.exact_rows], exact.upper[tol.exact_rows], rtol=0,
                       atol=1e-9)
