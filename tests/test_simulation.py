"""The log simulator against the real detector envelope: no false alarm in free motion,
collisions leave the envelope within a bounded delay, determinism, input validation."""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from iacli import load_config
from iacli.app.samples import envelope_check
from iacli.config import Config
from iacli.dynamics.envelope import torque_envelope
from iacli.dynamics.model import RobotModel, build_model
from iacli.simulation import (
    Collision,
    ControllerSettings,
    NoiseSettings,
    SimResult,
    SimulationError,
    draw_true_params,
    random_motion,
    simulate,
)

ROOT = Path(__file__).resolve().parents[1]
HIT = Collision("hit", 2.0, 2.07, (0.0, 0.0, 30.0, 25.0, 0.0, 0.0))
PUSH = Collision("push", 4.5, 6.5, (0.0, 0.0, -25.0, 20.0, 0.0, 0.0), ramp=0.25)


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(ROOT / "configs" / "lwa4p_detect_paper.yaml")


@pytest.fixture(scope="module")
def model(cfg: Config) -> RobotModel:
    return build_model(cfg)


def envelope_margin(model: RobotModel, res: SimResult, method: str) -> np.ndarray:
    """min(effort - lower, upper - effort) (T, n) of the detector's envelope."""
    lg = res.log
    assert lg.desired_acceleration is not None
    env = torque_envelope(model, lg.position, lg.velocity,
                          (lg.desired_acceleration, lg.desired_acceleration),
                          method=method, unit=res.unit)  # type: ignore[arg-type]
    return np.minimum(lg.effort - env.lower, env.upper - lg.effort)


# --------------------------------------------------------------------------- free motion


@pytest.mark.parametrize(("mode", "seed"), [("random", 1), ("random", 2), ("vertex", 3),
                                            ("vertex", 4), ("nominal", 5)])
def test_free_motion_never_leaves_the_envelope(cfg: Config, model: RobotModel, mode: str,
                                               seed: int) -> None:
    res = simulate(cfg, duration=5.0, seed=seed, true_params=mode,  # type: ignore[arg-type]
                   model=model, strict=True)
    assert res.unit == "current" and len(res.log) == 2500
    assert np.all(res.free)
    for method in ("exact", "ianea"):
        margin = envelope_margin(model, res, method)
        # zero false alarms before any filtering: inside at every sample and joint
        assert margin.min() > 0.0, (method, np.unravel_index(margin.argmin(), margin.shape))
    checks = res.truth["checks"]
    assert all(checks["ok"].values()), checks["ok"]
    assert max(checks["accel_error_max_settled"].values()) < 0.2
    assert min(checks["certificate_margin_min"].values()) > 0.3        # N·m
    assert max(checks["residual_max_abs"].values()) < 0.6               # N·m, [d] = ±1
    assert checks["velocity_noise_max"] <= 2e-4
    assert checks["samples_settled"] > 500
    json.dumps(res.truth, allow_nan=False)


def test_logged_quantities_are_what_the_truth_says(cfg: Config, model: RobotModel) -> None:
    res = simulate(cfg, duration=3.0, seed=7, true_params="random", model=model)
    lg = res.log
    ns = NoiseSettings()
    assert np.max(np.abs(lg.position - res.q_true)) <= 0.5 * ns.position_resolution * 1.0001
    assert np.max(np.abs(lg.velocity - res.qd_true)) <= ns.velocity
    assert lg.desired_position is not None and lg.desired_velocity is not None
    assert lg.desired_acceleration is not None
    np.testing.assert_allclose(lg.t, np.arange(1500) * 0.002)
    # at rest at both ends, within the joint limits
    for k, j in enumerate(cfg.joints):
        uj = cfg.urdf_info.joints[j]
        assert uj.lower is not None and uj.upper is not None
        assert uj.lower < lg.desired_position[:, k].min()
        assert lg.desired_position[:, k].max() < uj.upper
    assert np.all(lg.desired_velocity[[0, -1]] == 0.0)
    # the effort is a current: |effort| well inside the 8 A / 2 A limits
    assert np.all(np.abs(lg.effort[:, :4]) < 8) and np.all(np.abs(lg.effort[:, 4:]) < 2)
    truth = res.truth
    tp = truth["true_params"]
    m6 = tp["bodies"]["arm_6_link"]["mass"]
    assert 1.5 <= m6 <= 3.0 and tp["bodies"]["arm_6_link"]["uncertain"]
    for k, j in enumerate(cfg.joints):
        assert cfg.terms.coulomb[k].lo <= tp["joints"][j]["coulomb"] <= cfg.terms.coulomb[k].hi
    assert truth["controller"]["kp"] == 625.0 and truth["noise"]["velocity"] == 2e-4


def test_vertex_params_sit_at_box_corners(model: RobotModel) -> None:
    tp = draw_true_params(model, "vertex", rng=np.random.default_rng(3))
    for k in range(model.n):
        lo, hi = model.joint_box.coulomb[model.perm[k]]
        assert tp.coulomb[k] in (lo, hi)
        lo, hi = model.joint_box.coulomb_extra[model.perm[k]]
        assert tp.coulomb_extra[k] in (lo, hi)
    box = next(b for b in model.bodies if b.uncertain)
    body = tp.body(box.name)
    assert body.mass in (box.mass.lo, box.mass.hi)
    assert all(body.com[i] in tuple(box.com[i]) for i in range(3))


# --------------------------------------------------------------------------- collisions


@pytest.fixture(scope="module", params=[("random", 0), ("vertex", 1)])
def collided(request: Any, cfg: Config, model: RobotModel) -> SimResult:
    mode, seed = request.param
    return simulate(cfg, duration=8.0, seed=seed, true_params=mode, collisions=[HIT, PUSH],
                    model=model)


def test_collisions_leave_the_envelope_quickly(model: RobotModel, collided: SimResult) -> None:
    chk = envelope_check(model, collided, "exact")
    assert chk.false_alarms == 0
    assert min(chk.free_margin_min.values()) > 0.0
    hit, push = chk.exits
    # the collisions are larger than the envelope width at the joints they act on
    lg = collided.log
    assert lg.desired_acceleration is not None
    env = torque_envelope(model, lg.position, lg.velocity,
                          (lg.desired_acceleration, lg.desired_acceleration), unit="current")
    tpa = np.array([iv.lo for iv in model.config.terms.torque_per_amp or ()])
    assert 25.0 / tpa[3] > env.width[:, 3].max()
    # hit: 70 ms half-sine; out within 30 ms of its start (the observer's reaction)
    assert hit["delay"] is not None and 0.0 <= hit["delay"] <= 0.03, hit
    assert hit["first_exit"] < HIT.t_end
    assert set(hit["joints"]) <= {"arm_3_joint", "arm_4_joint"}
    # push: 0.5 s raised-cosine ramp; out before the ramp is complete
    assert push["delay"] is not None and 0.0 <= push["delay"] <= 0.4, push
    assert push["samples_outside"] > 500          # most of the 2 s push is flagged
    truth = collided.truth
    assert [c["kind"] for c in truth["collisions"]] == ["hit", "push"]
    assert truth["collisions"][0]["first_sample"] == 1000
    assert truth["collisions"][0]["peak_torque"]["arm_3_joint"] == 30.0
    assert truth["checks"]["ok"]["certificate"]
    # the external torque is exactly zero outside the spans
    span = np.zeros(len(lg), dtype=bool)
    for c in (HIT, PUSH):
        span |= (lg.t >= c.t_start) & (lg.t <= c.t_end)
    assert np.all(collided.tau_ext[~span] == 0.0)
    assert np.isclose(np.abs(collided.tau_ext[:, 2]).max(), 30.0, rtol=1e-2)


def test_collision_profiles() -> None:
    t = np.linspace(1.9, 2.2, 3001)
    s = HIT.shape(t)
    assert s[t < 2.0].max() == 0.0 and s[t > 2.07].max() == 0.0
    assert s.max() == pytest.approx(1.0, abs=1e-6)
    assert t[s.argmax()] == pytest.approx(2.035, abs=1e-4)
    t = np.linspace(4.0, 7.0, 30001)
    p = PUSH.shape(t)
    hold = (t >= 5.0) & (t <= 6.0)
    assert np.all(p[hold] == 1.0) and p[t < 4.5].max() == 0.0 and p[t > 6.5].max() == 0.0
    assert np.all(np.diff(p[(t >= 4.5) & (t <= 5.0)]) >= 0)


# --------------------------------------------------------------------------- determinism


def test_same_seed_same_log(cfg: Config, model: RobotModel) -> None:
    fast = ControllerSettings(preroll=0.3)
    a = simulate(cfg, duration=1.6, seed=11, model=model, controller=fast)
    b = simulate(cfg, duration=1.6, seed=11, model=model, controller=fast)
    c = simulate(cfg, duration=1.6, seed=12, model=model, controller=fast)
    for f in ("position", "velocity", "effort", "desired_position", "desired_acceleration"):
        np.testing.assert_array_equal(getattr(a.log, f), getattr(b.log, f))
    assert a.truth["true_params"] == b.truth["true_params"]
    assert not np.array_equal(a.log.effort, c.log.effort)
    # a collision changes nothing before it starts (separate random streams)
    hit = Collision("hit", 1.0, 1.06, (0.0, 0.0, 20.0, 20.0, 0.0, 0.0))
    d = simulate(cfg, duration=1.6, seed=11, model=model, controller=fast, collisions=[hit])
    before = a.log.t < 1.0
    np.testing.assert_array_equal(a.log.effort[before], d.log.effort[before])
    assert not np.array_equal(a.log.effort, d.log.effort)


# --------------------------------------------------------------------------- options


def test_torque_unit_and_explicit_payload(cfg: Config, model: RobotModel) -> None:
    tp = draw_true_params(model, "random", rng=np.random.default_rng(0))
    box = next(b for b in model.bodies if b.name == "arm_6_link")
    com = box.com_nom + np.array([0.0, 0.0, 0.03])
    tp = tp.with_body("arm_6_link", mass=2.8, com=com, inertia=1.8 * box.ic_ref)
    res = simulate(cfg, duration=3.0, seed=2, true_params=tp, unit="torque", model=model,
                   strict=True)
    assert res.unit == "torque"
    assert res.truth["true_params"]["mode"] == "explicit"
    assert res.truth["true_params"]["bodies"]["arm_6_link"]["mass"] == 2.8
    assert envelope_margin(model, res, "exact").min() > 0.0
    # a payload outside the box is refused
    with pytest.raises(SimulationError, match=r"mass 3\.5 kg outside"):
        simulate(cfg, duration=3.0, true_params=tp.with_body("arm_6_link", mass=3.5),
                 model=model)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"noise": NoiseSettings(velocity=0.02)}, "zero-velocity band"),
    ({"noise": NoiseSettings(effort=0.2)}, r"inside \[d\]"),
    ({"collisions": [Collision("hit", 1.0, 1.1, (1.0, 2.0))]}, "needs 6 values"),
    ({"collisions": [Collision("push", 2.5, 3.5, (0.0,) * 6)]}, "must lie in"),
    ({"duration": 2.001}, "whole number"),
    ({"controller": ControllerSettings(observer_gain=600.0)}, "unstable"),
    ({"true_params": "corner"}, "expected random, vertex, nominal"),
])
def test_bad_settings_are_refused(cfg: Config, model: RobotModel, kwargs: dict[str, Any],
                                  match: str) -> None:
    kw: dict[str, Any] = {"duration": 2.0, "model": model, **kwargs}
    with pytest.raises(SimulationError, match=match):
        simulate(cfg, **kw)


def test_a_weak_controller_is_flagged(cfg: Config, model: RobotModel,
                                      caplog: pytest.LogCaptureFixture) -> None:
    weak = ControllerSettings(omega=4.0, observer_gain=0.0)
    with caplog.at_level(logging.WARNING, logger="iacli.simulation"):
        res = simulate(cfg, duration=3.0, seed=1, controller=weak, model=model)
    assert not res.truth["checks"]["ok"]["accel_error_settled"]
    assert "accel_error_settled" in caplog.text
    with pytest.raises(SimulationError, match="self-check failed"):
        simulate(cfg, duration=3.0, seed=1, controller=weak, model=model, strict=True)


def test_random_motion_reverses_only_at_waypoints(cfg: Config) -> None:
    mo = random_motion(cfg, np.random.default_rng(5), 5000, 0.002)
    traj = mo.trajectory
    assert traj.q.shape == (5000, 6)
    assert mo.durations.sum() == pytest.approx(4999 * 0.002)
    assert np.all(traj.qd[0] == 0.0) and np.all(traj.qd[-1] == 0.0)
    assert np.max(np.abs(traj.qd)) < 1.257      # URDF velocity limit


def test_log_clock_offset(cfg: Config, model: RobotModel) -> None:
    hit = Collision("hit", 2.5, 2.56, (0.0, 0.0, 20.0, 20.0, 0.0, 0.0))
    res = simulate(cfg, duration=2.0, t0=1.0, seed=3, collisions=[hit], model=model)
    assert res.log.t[0] == 1.0 and res.log.t[-1] == pytest.approx(2.998)
    assert res.truth["t0"] == 1.0 and res.truth["collisions"][0]["first_sample"] == 750
    assert np.flatnonzero(res.tau_ext[:, 2])[0] == 751       # the half-sine is 0 at t_start
    with pytest.raises(SimulationError, match="must lie in the log"):
        simulate(cfg, duration=2.0, t0=1.0, collisions=[replace(hit, t_start=0.5)],
                 model=model)
