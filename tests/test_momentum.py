"""The acceleration-free (momentum) form of the detector against independent oracles.

* rows: ``M(q) qd`` (``pinocchio.crba``) and ``g - C^T qd`` (``computeCoriolisMatrix``,
  ``computeGeneralizedGravity``) for sampled parameters of the box, vertices included;
* the velocity-error and ``|M|`` bounds against sampled errors at the vertices of their box;
* containment: simulated 1 kHz logs (iacli's simulator, a true robot anywhere in the box,
  vertices included, bounded velocity noise) through three filters: 0 samples outside;
* exactness: the arg-max parameters of a bound, evaluated by pinocchio and filtered by
  scipy, attain it;
* never wider than the per-sample form with the true acceleration (non-negative filter,
  exact velocities), a theorem up to the trapezoidal rule's O(dt^2).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from robots import random_chain_urdf, write_config
from test_engine import sample_params

from iacli import load_config, torque_envelope
from iacli.config import Config, FilterSpec
from iacli.detection.detector import Detector
from iacli.detection.momentum import MomentumEnvelope, RecursiveFilter
from iacli.dynamics.exact import body_extremes
from iacli.dynamics.model import RobotModel, build_model
from iacli.dynamics.momentum import beta_velocity_error, mass_matrix_abs, momentum_rows
from iacli.logs.base import MemoryLog
from iacli.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]


def _chain_model(tmp: Path, seed: int = 1, **extra: Any) -> RobotModel:
    rng = np.random.default_rng(seed)
    (tmp / "c.urdf").write_text(random_chain_urdf(rng, 5))
    data: dict[str, Any] = {
        "robot": {"urdf": str(tmp / "c.urdf")},
        "uncertainty": {"links": {
            "l2": {"mass": {"scale": [0.5, 2.0]}, "com": {"x": [-0.05, 0.05],
                                                        "y": [-0.02, 0.03]},
                   "inertia": {"scale": [0.5, 1.5]}},
            "l5": {"mass": {"scale": [0.8, 1.2]}, "com": {"z": [-0.05, 0.05]}}}},
    }
    data.update(extra)
    return build_model(load_config(write_config(tmp, data)))


def _pin_with(model: RobotModel, pi: np.ndarray) -> Any:
    pm = model.pin_model.copy()
    for j in range(model.n):
        pm.inertias[j + 1] = pin.Inertia.FromDynamicParameters(pi[j])
    return pm


def _link_params(model: RobotModel, pi_joint: np.ndarray) -> list[np.ndarray]:
    """Link-frame parameters of each uncertain body from per-joint totals (n, 10)."""
    rest = model.rest_pi()
    return [np.linalg.solve(b.tmat, pi_joint[b.joint] - rest[b.joint])
            for b in model.uncertain_bodies]


def test_rows_match_pinocchio(tmp_path: Path) -> None:
    model = _chain_model(tmp_path)
    rng = np.random.default_rng(3)
    n, t = model.n, 9
    q = rng.uniform(-3, 3, (n, t))
    qd = rng.uniform(-2, 2, (n, t))
    rows = momentum_rows(model, q, qd)
    p = sample_params(model, rng, 6)
    for s in range(6):
        pm = _pin_with(model, p["pi"][s])
        data = pm.createData()
        links = _link_params(model, p["pi"][s])
        for k in range(t):
            qq, v = model.to_pin_q(q[:, k]), qd[:, k]
            mm = pin.crba(pm, data, qq)
            mm = np.triu(mm) + np.triu(mm, 1).T
            cc = pin.computeCoriolisMatrix(pm, data, qq, v)
            g = pin.computeGeneralizedGravity(pm, data, qq)
            mine_p = rows.p_rest[:, k] + sum(y[:, :, k] @ pl for y, pl in
                                             zip(rows.p_ys, links, strict=True))
            mine_b = rows.b_rest[:, k] + sum(y[:, :, k] @ pl for y, pl in
                                             zip(rows.b_ys, links, strict=True))
            scale = 1.0 + np.abs(mm @ v).max() + np.abs(g).max()
            assert np.abs(mine_p - mm @ v).max() <= 1e-12 * scale
            assert np.abs(mine_b - (g - cc.T @ v)).max() <= 1e-12 * scale
            # the magnitude bounds bound the terms (hence the values)
            assert np.all(np.abs(mine_p) <= rows.p_abs[:, k] * (1 + 1e-12) + 1e-12)
            assert np.all(np.abs(mine_b) <= rows.b_abs[:, k] * (1 + 1e-12) + 1e-12)


def test_velocity_error_and_mass_bounds(tmp_path: Path) -> None:
    model = _chain_model(tmp_path, 2)
    rng = np.random.default_rng(4)
    n, t = model.n, 6
    q = rng.uniform(-3, 3, (n, t))
    qd = rng.uniform(-2, 2, (n, t))
    eps = rng.uniform(0.01, 0.1, n)
    bound = beta_velocity_error(model, q, qd, eps)
    mabs = mass_matrix_abs(model, q)
    p = sample_params(model, rng, 8)
    worst = 0.0
    for s in range(8):
        pm = _pin_with(model, p["pi"][s])
        data = pm.createData()
        for k in range(t):
            qq = model.to_pin_q(q[:, k])
            mm = pin.crba(pm, data, qq)
            mm = np.triu(mm) + np.triu(mm, 1).T
            assert np.all(np.abs(mm) <= mabs[:, :, k] + 1e-12)

            def cor(v: np.ndarray) -> np.ndarray:
                return -pin.computeCoriolisMatrix(pm, data, qq, v).T @ v  # noqa: B023

            for _ in range(16):
                e = eps * rng.choice([-1.0, 1.0], n)          # vertices of the error box
                diff = np.abs(cor(qd[:, k]) - cor(qd[:, k] - e))
                ratio = np.where(diff > 1e-12, diff / np.maximum(bound[:, k], 1e-300), 0.0)
                worst = max(worst, float(ratio.max()))
    assert worst <= 1.0


# --------------------------------------------------------------------------- containment


def _lwa(form: str = "momentum", filt: FilterSpec | None = None, **det: Any) -> Config:
    cfg = load_config(ROOT / "configs" / "lwa4p_detect.yaml")
    d = dataclasses.replace(cfg.detection, form=form, **det)
    if filt is not None:
        d = dataclasses.replace(d, filter=filt)
    return dataclasses.replace(cfg, detection=d)


FILTERS = {
    "lowpass1": FilterSpec("lowpass", 1, 10.0, None),
    "butterworth2": FilterSpec("butterworth", 2, 8.0, None),
    "moving_average": FilterSpec("moving_average", 0, None, 0.05),
}


@pytest.fixture(scope="module")
def sims() -> list[Any]:
    cfg = _lwa()
    model = build_model(cfg)
    return [simulate(cfg, duration=3.0, dt=0.001, seed=seed, true_params=mode, model=model)
            for seed, mode in ((0, "vertex"), (1, "random"), (2, "vertex"))]


@pytest.mark.parametrize("filt", sorted(FILTERS))
def test_containment_simulated_1khz(sims: list[Any], filt: str) -> None:
    cfg = _lwa(filt=FILTERS[filt])
    model = build_model(cfg)
    for sim in sims:
        res = Detector(model, chunk=700).run(MemoryLog(sim.log))
        assert res.form == "momentum"
        assert res.samples == len(sim.log.t)
        assert res.events == [], (filt, res.events[:1])
        assert set(res.width_share) >= {"parameters", "disturbance", "velocity_error"}


def test_collision_found_momentum(sims: list[Any]) -> None:
    from iacli.simulation import Collision

    cfg = _lwa()
    model = build_model(cfg)
    hit = Collision("push", 1.5, 2.2, (0.0, 0.0, 6.0, 0.0, 0.0, 0.0))
    sim = simulate(cfg, duration=3.0, dt=0.001, seed=0, true_params="vertex",
                   collisions=[hit], model=model)
    res = Detector(model).run(MemoryLog(sim.log))
    assert res.events and 1.5 <= res.events[0].t_start <= 2.2
    assert "arm_3_joint" in res.events[0].joints
    # a segment's first sample (no step yet, width ~0) does not count as the minimum width
    assert min(np.array(res.width_min) / np.array(res.width_mean)) > 0.05


def test_jobs_pipeline_changes_nothing(sims: list[Any]) -> None:
    """--jobs 2 (rows of the next block in a thread, kernels split over threads) gives the
    same blocks, events and figures as one job, a glitch (restart) included."""
    import dataclasses as dc

    model = build_model(_lwa())
    lg = sims[1].log
    vel = np.array(lg.velocity)
    vel[1234, 2] = 1e308                       # a non-finite row: skipped, restarted
    vel[2100, 1] = np.nan                      # a missing velocity (a later block)
    lg = dc.replace(lg, velocity=vel)

    class Keep:
        def __init__(self) -> None:
            self.blocks: list[Any] = []

        def push(self, b: Any) -> None:
            self.blocks.append(b)

    out = []
    for jobs in (1, 2):
        keep = Keep()
        seen: list[int] = []
        res = Detector(model, jobs=jobs, chunk=700).run(MemoryLog(lg), sinks=(keep,),
                                                        progress=seen.append)
        assert seen[-1] == res.samples              # progress reaches the end
        out.append((res, np.concatenate([np.c_[b.signal, b.lower, b.upper, b.c0]
                                         for b in keep.blocks])))
    (r1, b1), (r2, b2) = out
    assert np.array_equal(b1, b2)
    assert r1.samples == r2.samples and r1.log.skipped == r2.log.skipped
    # the same report order (reasons by first location), whatever order the pipeline met them
    assert list(r1.log.skipped) == list(r2.log.skipped) and len(r1.log.skipped) >= 2
    assert list(r1.log.skipped_at) == list(r2.log.skipped_at)
    assert r1.width_mean == r2.width_mean and r1.width_min == r2.width_min
    assert r1.velocity_noise == r2.velocity_noise
    assert [e.as_dict() for e in r1.events] == [e.as_dict() for e in r2.events]
    assert sum(r1.log.skipped.values()) >= 1


def test_momentum_errors_stop_the_worker_and_nothing_unchecked_passes(sims: list[Any]
                                                                     ) -> None:
    """An error while streaming leaves no worker thread; a log where every sample starts a
    segment (no sample can be compared) is an error, not a pass; --method ianea is
    reported as exact with a warning (the momentum form's bound is exact)."""
    import dataclasses as dc
    import threading

    from iacli.errors import LogError

    model = build_model(_lwa())
    lg = sims[0].log

    class Broken(MemoryLog):
        def chunks(self, size: int = 65536) -> Any:
            yield from list(super().chunks(700))[:3]
            raise LogError("broken reader")

    before = {t.ident for t in threading.enumerate()}
    with pytest.raises(LogError, match="broken reader"):
        Detector(model, jobs=2, chunk=700).run(Broken(lg))
    assert {t.ident for t in threading.enumerate()} <= before
    vel = np.array(lg.velocity)
    vel[1::2, 2] = np.nan                      # every other sample without velocity
    with pytest.raises(LogError, match="no sample could be checked"):
        Detector(model).run(MemoryLog(dc.replace(lg, velocity=vel)))
    res = Detector(model, "ianea").run(MemoryLog(lg))
    assert res.method == "exact" and any("--method ianea" in w for w in res.warnings)


# --------------------------------------------------------------------------- exactness


def _smooth_motion(n: int, t: np.ndarray, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.3, 1.0, n)
    w = 2 * np.pi * rng.uniform(0.2, 0.7, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    q = amp * np.sin(w * t[:, None] + ph)
    qd = amp * w * np.cos(w * t[:, None] + ph)
    qdd = -amp * w**2 * np.sin(w * t[:, None] + ph)
    return q, qd, qdd


def _oracle_statistic(model: RobotModel, pi: np.ndarray, rotor: np.ndarray,
                      viscous: np.ndarray, q: np.ndarray, qd: np.ndarray, t: np.ndarray,
                      filt: RecursiveFilter) -> np.ndarray:
    """The filtered step statistic of one robot (model order), from pinocchio alone."""
    from scipy.signal import lfilter

    y = _step_x(model, pi, q, qd, t, rotor, viscous)
    assert filt.sos is not None
    for sec in filt.sos:
        y = lfilter(sec[:3], sec[3:], y, axis=0)
    return np.asarray(y)


def test_bound_attained_by_its_argmax(tmp_path: Path) -> None:
    terms = {"motors": {"rotor_inertia": {"all": [0.1, 0.4]}},
             "friction": {"viscous": {"all": [1.0, 3.0]}}}
    model = _chain_model(tmp_path, 5, **terms)
    n = model.n
    fs = 500.0
    t = np.arange(400) / fs
    q, qd, _ = _smooth_motion(n, t, 7)
    spec = FilterSpec("lowpass", 2, 6.0, None)
    env = MomentumEnvelope(model, spec, fs, "torque", "sampled", np.zeros(n))
    out = env.push(t, q, qd, np.zeros((len(t), n)))
    inv = np.argsort(model.perm)
    # rebuild the filtered rows of sample k and take the arg-max of each body
    k = 333
    rows = momentum_rows(model, q[:, inv].T, qd[:, inv].T)
    w = np.concatenate([[0.0], 1.0 / np.diff(t)])
    filt = RecursiveFilter(spec, fs)

    def filtered(pr: np.ndarray, br: np.ndarray) -> np.ndarray:
        x = np.zeros_like(pr)
        x[..., 1:] = (pr[..., 1:] - pr[..., :-1]) * w[1:] + 0.5 * (br[..., 1:] + br[..., :-1])
        flat = x.reshape(-1, x.shape[-1]).T
        y, _ = filt.apply(flat, None)
        return np.asarray(y.T.reshape(x.shape))

    rotor_f = filtered(qd[:, inv].T, np.zeros((n, len(t))))[:, k]
    visc_f = filtered(np.zeros((n, len(t))), qd[:, inv].T)[:, k]
    for j in range(n):          # model order joint j
        pi_joint = model.rest_pi().copy()
        for bi, b in enumerate(model.uncertain_bodies):
            yf = filtered(rows.p_ys[bi], rows.b_ys[bi])[j, :, k]
            ex = body_extremes(b, yf[:, None], want_args=True)
            assert ex.args_upper is not None
            m_, c_, ic_ = (a[..., 0] for a in ex.args_upper)
            pi_joint[b.joint] += b.tmat @ b.pi_link(float(m_), c_, ic_)
        jb = model.joint_box
        rotor = np.where(rotor_f >= 0, jb.rotor[:, 1], jb.rotor[:, 0])
        visc = np.where(visc_f >= 0, jb.viscous[:, 1], jb.viscous[:, 0])
        # only joint j's own bound is attained by this choice of rotor / viscous signs
        y = _oracle_statistic(model, pi_joint, rotor, visc, q[:, inv], qd[:, inv], t, filt)
        upper = out.upper[k, model.perm.tolist().index(j)]
        assert y[k, j] <= upper + 1e-9 * (1 + abs(upper))
        assert y[k, j] >= upper - 1e-8 * (1 + abs(upper)), (j, y[k, j], upper)


def test_never_wider_than_per_sample_with_true_acceleration(tmp_path: Path) -> None:
    """Rigid-body box only, exact velocities, non-negative filter: the momentum width is at
    most the per-sample width with the true acceleration (both filtered alike: the step's
    two-sample mean through h), up to the trapezoidal rule's O(dt^2)."""
    model = _chain_model(tmp_path, 6)
    n = model.n
    fs = 1000.0
    t = np.arange(1500) / fs
    q, qd, qdd = _smooth_motion(n, t, 8)
    spec = FilterSpec("lowpass", 1, 5.0, None)
    env = MomentumEnvelope(model, spec, fs, "torque", "sampled", np.zeros(n))
    mom = env.push(t, q, qd, np.zeros((len(t), n)))
    ps = torque_envelope(model, q, qd, qdd, backend="numpy")
    wps = ps.upper - ps.lower
    step = np.zeros_like(wps)
    step[1:] = 0.5 * (wps[1:] + wps[:-1])
    filt = RecursiveFilter(spec, fs)
    wf, _ = filt.apply(step, None)
    wm = mom.upper - mom.lower
    assert np.all(wm[1:] <= wf[1:] * (1 + 1e-4) + 1e-6)
    ratio = float(np.median(wm[200:] / wf[200:]))
    assert ratio < 1.0            # and in practice strictly narrower (one pi per window)


def test_momentum_needs_no_acceleration_and_warns_on_it(sims: list[Any]) -> None:
    cfg = _lwa()
    paper = load_config(ROOT / "configs" / "lwa4p_detect_paper.yaml")
    cfg = dataclasses.replace(cfg, terms=dataclasses.replace(
        cfg.terms, acceleration_error=paper.terms.acceleration_error))
    res = Detector(build_model(cfg)).run(MemoryLog(sims[0].log))
    assert res.acceleration_source == "none"
    assert any("acceleration_error is declared but not used" in w for w in res.warnings)


def test_auto_form_without_velocities_is_per_sample(sims: list[Any]) -> None:
    lg = sims[0].log
    no_vel = dataclasses.replace(lg, velocity=np.full_like(np.asarray(lg.velocity), np.nan))
    cfg = _lwa(form="auto")
    paper = load_config(ROOT / "configs" / "lwa4p_detect_paper.yaml")
    cfg = dataclasses.replace(cfg, terms=dataclasses.replace(
        cfg.terms, acceleration_error=paper.terms.acceleration_error))
    res = Detector(build_model(cfg)).run(MemoryLog(no_vel))
    assert res.form == "per_sample"


def _step_x(model: RobotModel, pi: np.ndarray, q: np.ndarray, qd: np.ndarray,
            t: np.ndarray, rotor: np.ndarray | float = 0.0,
            viscous: np.ndarray | float = 0.0) -> np.ndarray:
    """The unfiltered step statistic (T, n) of one robot (model order): rigid body plus
    rotor inertia and viscous friction, from pinocchio alone."""
    pm = _pin_with(model, pi)
    data = pm.createData()
    tt, n = q.shape
    p = np.empty((tt, n))
    beta = np.empty((tt, n))
    for k in range(tt):
        qq = model.to_pin_q(q[k])
        mm = pin.crba(pm, data, qq)
        mm = np.triu(mm) + np.triu(mm, 1).T
        p[k] = mm @ qd[k] + rotor * qd[k]
        beta[k] = (pin.computeGeneralizedGravity(pm, data, qq)
                   - pin.computeCoriolisMatrix(pm, data, qq, qd[k]).T @ qd[k]
                   + viscous * qd[k])
    x = np.zeros((tt, n))
    x[1:] = (p[1:] - p[:-1]) / np.diff(t)[:, None] + 0.5 * (beta[1:] + beta[:-1])
    return x


@pytest.mark.parametrize("filt", sorted(FILTERS))
def test_friction_offset_and_velocity_error_beyond_the_band(tmp_path: Path,
                                                             filt: str) -> None:
    """Regression (review): an asymmetric [F_c2] counted once; a velocity error larger than
    the zero-velocity band flips the true Coulomb sign; the moving average's last |Dh| tap
    bounds the velocity error leaving the window."""
    eps = 0.05
    terms = {"friction": {"coulomb": {"all": 1.0}, "coulomb_extra": {"all": [0.3, 0.5]},
                          "zero_velocity_band": {"all": [-0.01, 0.01]}},
             "velocity_error": {"all": eps}}
    model = _chain_model(tmp_path, 9, **terms)
    n = model.n
    fs = 250.0
    t = np.arange(600) / fs
    q, qd_true, _ = _smooth_motion(n, t, 11)
    qd_true *= 0.2                      # slow: many samples near zero velocity
    rng = np.random.default_rng(12)
    e = eps * rng.choice([-1.0, 1.0], qd_true.shape)
    qd_meas = qd_true + e
    inv = np.argsort(model.perm)
    for extra in (0.3, 0.5):
        x = _step_x(model, model.nominal_pi(), q[:, inv], qd_true[:, inv], t)
        fric = 1.0 * np.sign(qd_true[:, inv]) + extra
        x[1:] += 0.5 * (fric[1:] + fric[:-1])
        effort = np.zeros_like(x)
        effort[:-1] = x[1:]             # held: the effort at m-1 is step m's mean
        env = MomentumEnvelope(model, FILTERS[filt], fs, "torque", "held", np.full(n, eps))
        out = env.push(t, q, qd_meas, effort[:, model.perm])
        assert np.all(out.signal >= out.lower) and np.all(out.signal <= out.upper), extra


@pytest.mark.parametrize("spec", [FilterSpec("lowpass", 2, 8.0, None),
                                  FilterSpec("butterworth", 2, 8.0, None),
                                  FilterSpec("moving_average", 1, None, 0.01),
                                  FilterSpec("none", 1, None, None)])
def test_filter_layouts_agree_across_blocks(spec: FilterSpec) -> None:
    """The envelope filters channel-major (C, T) blocks: the same values as (T, C), and a
    stream cut into blocks (state carried) equals the whole stream filtered at once."""
    x = np.random.default_rng(4).normal(size=(300, 13))    # 13: a full and a part lane group
    filt = RecursiveFilter(spec, 500.0)
    whole, _ = filt.apply(x, None)
    parts, state = [], None
    for a, b in ((0, 7), (7, 150), (150, 300)):
        y, state = filt.apply(np.ascontiguousarray(x[a:b].T), state, axis=1)
        parts.append(y)
    assert np.allclose(np.concatenate(parts, axis=1).T, whole, rtol=1e-12, atol=1e-14)
