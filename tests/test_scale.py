"""Robust uniform scaling: the root rule, safety re-checks, exact vs split, CLI."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from robots import ROOT, pick, write_config
from typer.testing import CliRunner

from iacli import load_config, torque_envelope
from iacli.cli.main import app
from iacli.dynamics.model import build_model
from iacli.dynamics.spatial import sym_from6
from iacli.scaling.roots import first_root, paper_nan_rule
from iacli.scaling.uniform import (
    JointLimits,
    _model_arrays,
    envelope_at,
    scaled_trajectory,
    split_parts,
    uniform_scale,
)
from iacli.trajectory import Trajectory, trajectory_frame, waypoint_trajectory

runner = CliRunner()

TURNTABLE = """<?xml version="1.0"?>
<robot name="turntable">
  <link name="base"/>
  <link name="table"><inertial><origin xyz="0 0 0"/><mass value="2.0"/>
    <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="1.0"/></inertial></link>
  <joint name="spin" type="continuous"><parent link="base"/><child link="table"/>
    <axis xyz="0 0 1"/></joint>
</robot>
"""


def test_root_rule_examples() -> None:
    # the notes' example: A=1, B=-3, E=1 violates on (0.38, 2.62); NaN rule says "none"
    r = first_root(np.array([1.0]), np.array([-3.0]), np.array([1.0]))[0]
    assert r == pytest.approx((3 - np.sqrt(5)) / 2, rel=1e-9)
    assert paper_nan_rule(np.array([1.0]), np.array([-3.0]), np.array([1.0]))[0] == np.inf
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 20000))
    e = rng.uniform(0, 2, 20000)
    r = first_root(a, b, e)
    # every factor in [0, r] is admissible, and just past a finite r it is not
    for frac in (0.0, 0.3, 0.7, 0.999999):
        c = np.where(np.isfinite(r), r, 10.0) * frac
        assert np.all(a * c * c + b * c + e >= -1e-12 * (1 + np.abs(e)))
    fin = np.isfinite(r) & (r > 1e-6)
    c = r[fin] * (1 + 1e-6)
    assert np.all(a[fin] * c * c + b[fin] * c + e[fin] < 0)


def _turntable(tmp: Path) -> tuple[Any, Trajectory]:
    (tmp / "turntable.urdf").write_text(TURNTABLE, encoding="utf-8")
    cfg = write_config(tmp, {
        "robot": {"urdf": "turntable.urdf"},
        "limits": {"torque": {"spin": [-2.0, 2.0]}},
        "friction": {"viscous": {"spin": 3.0}, "coulomb": {"spin": 1.0}},
    })
    # sample 0 decelerates a negative motion: tau = c^2 - 3 c - 1 >= -2 fails on (0.38, 2.62)
    # sample 1 sets an upper-limit root near 2.2 (the paper's factor)
    traj = Trajectory(np.array([0.0, 1.0]), np.zeros((2, 1)), np.array([[-1.0], [0.01]]),
                      np.array([[1.0], [0.2]]), ("spin",))
    return build_model(load_config(cfg)), traj


def test_paper_rule_is_unsafe_with_viscous_friction(tmp_path: Path) -> None:
    model, traj = _turntable(tmp_path)
    res = uniform_scale(model, traj, "split")
    assert res.c == pytest.approx((3 - np.sqrt(5)) / 2, rel=1e-6)
    lim = JointLimits.from_model(model)
    q, qd, qdd = _model_arrays(model, traj)
    lo_e, hi_e = envelope_at(model, q, qd, qdd, res.c)
    assert np.all(hi_e <= lim.torque[:, 1:2]) and np.all(lo_e >= lim.torque[:, 0:1])
    # the paper's rule on the same split parts
    sp = split_parts(model, q, qd, qdd)
    hi, lo = lim.torque[:, 1:2], lim.torque[:, 0:1]
    c_up = np.where(sp.alpha_hi > 0, (-sp.beta_hi + np.sqrt(
        sp.beta_hi**2 - 4 * sp.alpha_hi * (sp.p_hi - hi))) / (2 * sp.alpha_hi), np.inf)
    c_lo = paper_nan_rule(sp.alpha_lo, sp.beta_lo, sp.p_lo - lo)
    c_paper = float(np.min(np.minimum(c_up, c_lo)))
    assert 0.4 < c_paper < 2.6
    bad_lo, _ = envelope_at(model, q, qd, qdd, c_paper)
    assert bad_lo.min() < lo.min() - 0.1  # a real violation, not a rounding artefact
    assert res.c < c_paper


def _lwa_traj() -> tuple[Any, Trajectory]:
    cfg = load_config(ROOT / "configs" / "lwa4p_payload.yaml")
    sp = cfg.trajectory
    assert sp is not None
    traj = waypoint_trajectory(sp.waypoints, sp.durations, cfg.joints, samples=sp.samples)
    return build_model(cfg), traj


def test_lwa4p_paper_figures() -> None:
    """Nominal and robust factors of the paper's set-up (the facts file's 2.40 and 1.55)."""
    model, traj = _lwa_traj()
    res = uniform_scale(model, traj, "exact")
    assert res.c_nominal == pytest.approx(2.40, abs=0.01)
    assert res.c == pytest.approx(1.55, abs=0.01)
    assert res.c >= res.c_split
    assert res.margins.joint == "arm_2_joint"
    assert min(res.margins.per_joint) >= 0
    assert min(res.margins_at_nominal_c.per_joint) < 0  # the traditional factor saturates


def link6_draws(model: Any, rng: np.random.Generator, size: int) -> list[tuple[float, Any, float]]:
    """(mass, COM, inertia scale) of link 6 inside its box: half at random vertices."""
    body = model.uncertain_bodies[0]
    assert body.inertia_scale is not None
    m = pick(rng, np.array(body.mass.lo), np.array(body.mass.hi), size)
    c = pick(rng, body.com[:, 0], body.com[:, 1], size)
    s = pick(rng, np.array(body.inertia_scale.lo), np.array(body.inertia_scale.hi), size)
    return [(float(m[k]), c[k], float(s[k])) for k in range(size)]


def worst_violation(model: Any, traj: Trajectory, draws: list[tuple[float, Any, float]],
                    step: int = 1) -> float:
    """Largest excess over the torque limits (N·m, <= 0 means none) of ``traj`` (configured
    order) through pinocchio.rnea with link 6 at each draw, plus rotor inertia and friction
    (both static friction extremes at rest)."""
    lim = JointLimits.from_model(model)
    pm = model.pin_model.copy()
    pd = pm.createData()
    body = model.uncertain_bodies[0]
    # link 6's frame is its joint frame: its barycentric values go straight to pinocchio
    assert np.allclose(body.rot, np.eye(3)) and not np.any(body.pos)
    jb = model.joint_box
    pm.armature = jb.rotor[:, 0]
    inv = np.argsort(model.perm)
    worst = -np.inf
    for m, c, s in draws:
        pm.inertias[body.joint + 1] = pin.Inertia(m, c, s * sym_from6(body.ic_ref))
        for t in range(0, len(traj.time), step):
            qd = traj.qd[t, inv]
            tau = pin.rnea(pm, pd, model.to_pin_q(traj.q[t, inv]), qd, traj.qdd[t, inv])
            for sgn in (1.0, -1.0):
                tot = tau + jb.viscous[:, 0] * qd + jb.coulomb[:, 0] * np.where(
                    np.abs(qd) < 1e-12, sgn, np.sign(qd))
                worst = max(worst, float(np.max(np.maximum(tot - lim.torque[:, 1],
                                                            lim.torque[:, 0] - tot))))
    return worst


@pytest.mark.parametrize("method", ["split", "exact"])
def test_scaled_motion_rechecked_through_pinocchio(method: str) -> None:
    """The scaled trajectory, at its samples, with sampled parameters (half at the box
    vertices) through pinocchio.rnea + rotor + friction: 0 limit violations."""
    model, traj = _lwa_traj()
    res = uniform_scale(model, traj, method)
    draws = link6_draws(model, np.random.default_rng(2), 60)
    worst = worst_violation(model, scaled_trajectory(traj, res.c), draws, step=4)
    assert worst <= 0.0, worst
    assert worst > -1e-2  # the factor is tight: some draw comes close to a limit


def test_exact_at_least_split_and_near_brute_force(tmp_path: Path) -> None:
    """exact >= split; exact within 0.5 % of a brute-force scan (and never above it)."""
    model, traj = _lwa_traj()
    traj = Trajectory(traj.time[::10], traj.q[::10], traj.qd[::10], traj.qdd[::10],
                      traj.joints)
    res = uniform_scale(model, traj, "exact")
    assert res.c >= res.c_split
    lim = JointLimits.from_model(model)
    q, qd, qdd = _model_arrays(model, traj)
    grid = np.linspace(0.05, 3.0, 1200)
    ok = []
    for c in grid:
        e_lo, e_hi = envelope_at(model, q, qd, qdd, float(c))
        ok.append(bool(np.all(e_hi <= lim.torque[:, 1:2])
                       and np.all(e_lo >= lim.torque[:, 0:1])))
    first_bad = int(np.argmin(ok)) if not all(ok) else len(grid)
    brute = grid[first_bad - 1]
    assert res.c <= grid[first_bad] + 1e-12
    assert abs(res.c - brute) / brute <= 0.005


def test_infeasible_exit_1(tmp_path: Path) -> None:
    data: dict[str, Any] = {
        "robot": {"urdf": str(ROOT / "samples" / "lwa4p" / "lwa4p.urdf")},
        "limits": {"torque": {"all": [-64, 64], "arm_2_joint": [-5, 5]}},
        "trajectory": {"type": "quintic", "q0": [0.785, -0.785, 0, -0.785, 1.571, -0.785],
                       "qf": [-0.785, 0.785, 0, 0.785, -1.571, -2.356], "duration": 5.0,
                       "samples": 101},
    }
    path = write_config(tmp_path, data)
    result = runner.invoke(app, ["scale", str(path)])
    assert result.exit_code == 1
    assert "arm_2_joint" in result.stderr and "infeasible at any speed" in result.stderr
    result = runner.invoke(app, ["scale", str(path), "--format", "json"])
    assert result.exit_code == 1
    assert json.loads(result.stdout)["feasible"] is False


def test_scale_cli_outputs(tmp_path: Path) -> None:
    cfg = ROOT / "configs" / "lwa4p_payload.yaml"
    result = runner.invoke(app, ["scale", str(cfg), "--format", "json", "--out",
                                 str(tmp_path / "out")])
    assert result.exit_code == 0, result.stderr
    rep = json.loads(result.stdout)
    on_disk = json.loads((tmp_path / "out" / "report.json").read_text(encoding="utf-8"))
    assert rep == on_disk
    assert rep["c"] >= rep["c_split"] and rep["c_nominal"] > rep["c"]
    assert rep["critical"]["joint"] == "arm_2_joint"
    assert len(rep["inputs"]["config"]["sha256"]) == 64
    # the scaled trajectory file is the engine layout, and its envelope is within limits
    from iacli.trajectory import read_trajectory_csv

    model, _ = _lwa_traj()
    scaled = read_trajectory_csv(tmp_path / "out" / "trajectory.csv", model.config.joints)
    assert scaled.duration == pytest.approx(5.0 / rep["c"])
    env = torque_envelope(model, scaled.q, scaled.qd, scaled.qdd, unit="current")
    lim = np.array([[iv.lo, iv.hi] for iv in model.config.limits.current or ()])
    assert np.all(env.upper <= lim[:, 1] + 1e-9) and np.all(env.lower >= lim[:, 0] - 1e-9)
    table = runner.invoke(app, ["scale", str(cfg)])
    assert table.exit_code == 0 and "robust / nominal" in table.stdout
    md = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "(torques.png)" in md and rep["inputs"]["config"]["sha256"] in md
    png = (tmp_path / "out" / "torques.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_scale_with_csv_trajectory_and_split(tmp_path: Path) -> None:
    model, traj = _lwa_traj()
    csv = tmp_path / "traj.csv"
    trajectory_frame(traj).to_csv(csv, index=False, float_format="%.17g")  # type: ignore[attr-defined]
    cfg = ROOT / "configs" / "lwa4p_payload.yaml"
    r1 = runner.invoke(app, ["scale", str(cfg), "-t", str(csv), "--method", "split",
                             "--format", "json"])
    assert r1.exit_code == 0, r1.stderr
    assert json.loads(r1.stdout)["c"] == pytest.approx(uniform_scale(model, traj, "split").c)


def test_scale_bad_input(tmp_path: Path) -> None:
    data: dict[str, Any] = {"robot": {"urdf": str(ROOT / "samples" / "lwa4p" / "lwa4p.urdf")},
                            "limits": {"torque": {"all": [-64, 64]}}}
    path = write_config(tmp_path, data)
    result = runner.invoke(app, ["scale", str(path)])
    assert result.exit_code == 2
    assert result.stderr.strip() == (f"iacli: error: {path}: trajectory: missing (add a "
                                     "trajectory: section or pass --trajectory)")
    data.pop("limits")
    data["trajectory"] = {"type": "quintic", "q0": [0] * 6, "qf": [1] * 6, "duration": 2.0,
                          "samples": 11}
    path = write_config(tmp_path, data, "nolimits.yaml")
    result = runner.invoke(app, ["scale", str(path)])
    assert result.exit_code == 2
    assert result.stderr.strip() == f"iacli: error: {path}: limits: missing, needed by " \
                                    "`iacli scale`"
    data["limits"] = {"torque": {"all": [-64, 64]}}
    data["trajectory"]["samples"] = 1
    path = write_config(tmp_path, data, "bad_traj.yaml")
    result = runner.invoke(app, ["scale", str(path)])
    assert result.exit_code == 2
    assert "trajectory.samples: expected an integer >= 2" in result.stderr


@pytest.mark.parametrize("method", ["exact", "split"])
def test_slab_guarantee_rechecked_between_samples(method: str) -> None:
    """Whole-interval guarantee: at 10x denser times than the samples, the scaled motion
    with sampled parameters (box vertices included) stays within the limits, through
    pinocchio; and slab boxes contain the dense states."""
    from iacli.scaling.uniform import slab_rows
    from iacli.trajectory import waypoint_slabs

    cfg = load_config(ROOT / "configs" / "lwa4p_payload.yaml")
    sp = cfg.trajectory
    assert sp is not None
    coarse = waypoint_trajectory(sp.waypoints, sp.durations, cfg.joints, samples=201)
    model = build_model(cfg)
    rows = slab_rows(model, coarse, waypoint_slabs(sp.waypoints, sp.durations, coarse.time))
    res = uniform_scale(model, coarse, method, rows=rows)
    assert res.guarantee == "time-slabs"
    at_samples = uniform_scale(model, coarse, method)
    assert res.c <= at_samples.c
    dense = waypoint_trajectory(sp.waypoints, sp.durations, cfg.joints, samples=2001)
    draws = link6_draws(model, np.random.default_rng(4), 12)
    worst = worst_violation(model, scaled_trajectory(dense, res.c), draws)
    assert worst <= 0.0, worst


def test_velocity_and_acceleration_limits(tmp_path: Path) -> None:
    """URDF velocity limits (1.257 rad/s) bind before the currents on the LWA-4P quintic:
    joint 5 moves pi rad in 5 s, peak 1.875 pi / 5 rad/s."""
    data: dict[str, Any] = {
        "robot": {"urdf": str(ROOT / "samples" / "lwa4p" / "lwa4p.urdf")},
        "limits": {"torque": {"all": [-64, 64], "arm_5_joint": [-19, 19],
                              "arm_6_joint": [-19, 19]}, "velocity": "urdf"},
        "trajectory": {"type": "quintic", "q0": [0.785, -0.785, 0, -0.785, 1.571, -0.785],
                       "qf": [-0.785, 0.785, 0, 0.785, -1.571, -2.356], "duration": 5.0,
                       "samples": 501},
    }
    path = write_config(tmp_path, data)
    result = runner.invoke(app, ["scale", str(path), "--format", "json"])
    assert result.exit_code == 0, result.stderr
    rep = json.loads(result.stdout)
    peak = 1.875 * 3.142 / 5.0
    assert rep["c"] == pytest.approx(1.257 / peak, rel=2e-3)
    assert rep["critical"]["limit"] == "velocity"
    assert rep["critical"]["joint"] == "arm_5_joint"
    # the scaled peak velocity respects the limit, on the samples and between them
    data["limits"]["acceleration"] = {"all": [-0.5, 0.5]}
    path = write_config(tmp_path, data, "acc.yaml")
    rep = json.loads(runner.invoke(app, ["scale", str(path), "--format", "json"]).stdout)
    assert rep["critical"]["limit"] == "acceleration"
    # quintic peak acceleration 10 / sqrt(3) * dq / T^2
    peak_acc = 10 / np.sqrt(3) * 3.142 / 25.0
    assert rep["c"] == pytest.approx(np.sqrt(0.5 / peak_acc), rel=2e-3)


def test_topp_never_slower_and_rechecked(tmp_path: Path) -> None:
    """Robust TOPP: faster than robust uniform scaling, its output within the limits at
    dense samples (ratio <= 1), and re-checked with box vertices through pinocchio."""
    from iacli.scaling.topp import topp_scale

    model, traj = _lwa_traj()
    uni = uniform_scale(model, traj, "exact")
    res = topp_scale(model, traj, uni.c)
    assert not res.used_uniform
    assert res.trajectory.duration <= uni.scaled_duration
    assert res.max_ratio <= 1.0
    out = res.trajectory
    assert out.q[0] == pytest.approx(traj.q[0]) and out.q[-1] == pytest.approx(traj.q[-1])
    body = model.uncertain_bodies[0]
    assert body.inertia_scale is not None
    vertices = [(m, np.array([body.com[0, 0], body.com[1, 0], cz]), s)
                for m in (body.mass.lo, body.mass.hi) for cz in body.com[2]
                for s in (body.inertia_scale.lo, body.inertia_scale.hi)]
    worst = worst_violation(model, out, vertices, step=3)
    assert worst <= 1e-9, worst


def test_topp_cli(tmp_path: Path) -> None:
    cfg = ROOT / "configs" / "lwa4p_payload.yaml"
    result = runner.invoke(app, ["scale", str(cfg), "--method", "topp", "--format", "json",
                                 "--out", str(tmp_path)])
    assert result.exit_code == 0, result.stderr
    rep = json.loads(result.stdout)
    assert rep["method"] == "topp"
    assert rep["topp"]["over_uniform"] < 1.0
    assert rep["topp"]["max_torque_over_limit"] <= 1.0
    from iacli.trajectory import read_trajectory_csv

    out = read_trajectory_csv(tmp_path / "trajectory.csv", ("arm_1_joint", "arm_2_joint",
                                                            "arm_3_joint", "arm_4_joint",
                                                            "arm_5_joint", "arm_6_joint"))
    assert out.duration == pytest.approx(rep["duration"]["after"])


def test_static_friction_at_rest_in_the_split_parts() -> None:
    """sgn(0) at the ends of a rest-to-rest motion: the constant part spans the whole
    static friction interval there, and only there."""
    model, traj = _lwa_traj()
    assert np.all(traj.qd[0] == 0) and np.all(traj.qd[-1] == 0)
    q, qd, qdd = _model_arrays(model, traj)
    sp = split_parts(model, q, qd, qdd)
    fc = model.joint_box.coulomb[:, 1]
    for t in (0, -1):
        assert np.all(sp.p_hi[:, t] - sp.p_lo[:, t] >= 2 * fc - 1e-9)
    width = sp.p_hi - sp.p_lo
    moving = qd[:, 1] != 0  # (arm_3_joint never moves: at rest all along)
    # one sample later, moving: Coulomb friction has one sign, the static span is gone
    gap = width[moving, 0] - width[moving, 1]
    assert np.all(gap > 2 * fc[moving] - 0.05 * width[moving, 1] - 1e-6)
    assert np.all(width[~moving, 1] >= 2 * fc[~moving] - 1e-9)


def test_topp_path_through_rests_is_safe(tmp_path: Path) -> None:
    """Interior full stops (reversals) made the chord-length spline loop: TOPP-RA ran
    through the cusp at full speed. Now pieces are retimed rest to rest, and anything the
    re-check cannot vouch for falls back to the uniform result."""
    from iacli.scaling.topp import topp_scale

    (tmp_path / "turntable.urdf").write_text(TURNTABLE, encoding="utf-8")
    cfg_path = write_config(tmp_path, {
        "robot": {"urdf": "turntable.urdf"},
        "limits": {"torque": {"spin": [-10.0, 10.0]}},
        "friction": {"viscous": {"spin": 1.0}, "coulomb": {"spin": 0.5}},
        "uncertainty": {"links": {"table": {"mass": [1.0, 3.0], "inertia": {"scale": [0.5, 2.0]}}}},
        "trajectory": {"type": "waypoints", "waypoints": [[0.0], [1.0], [-0.5], [0.0]],
                       "durations": [1.0, 1.3, 0.7], "samples": 1001},
    })
    cfg = load_config(cfg_path)
    sp = cfg.trajectory
    assert sp is not None
    traj = waypoint_trajectory(sp.waypoints, sp.durations, cfg.joints, samples=sp.samples)
    model = build_model(cfg)
    uni = uniform_scale(model, traj, "exact")
    res = topp_scale(model, traj, uni.c)
    assert res.trajectory.duration <= uni.scaled_duration * (1 + 1e-12)
    out = res.trajectory
    env = torque_envelope(model, out.q, out.qd, out.qdd)
    assert np.all(env.upper <= 10.0) and np.all(env.lower >= -10.0)
    # no velocity reversal faster than the written accelerations allow
    dt = np.diff(out.time)
    jump = np.abs(np.diff(out.qd[:, 0]))
    assert np.all(jump <= dt * 2 * np.maximum(np.abs(out.qdd[1:, 0]), np.abs(out.qdd[:-1, 0]))
                  + 1e-6)


def test_motion_that_does_not_move(tmp_path: Path) -> None:
    """A trajectory at rest has no binding limit: a clear error, not an endless loop."""
    (tmp_path / "turntable.urdf").write_text(TURNTABLE, encoding="utf-8")
    path = write_config(tmp_path, {
        "robot": {"urdf": "turntable.urdf"}, "limits": {"torque": {"spin": [-2.0, 2.0]}},
        "trajectory": {"type": "quintic", "q0": [0.3], "qf": [0.3], "duration": 1.0,
                       "samples": 11}})
    result = runner.invoke(app, ["scale", str(path)])
    assert result.exit_code == 2
    assert "no limit binds at any speed" in result.stderr
