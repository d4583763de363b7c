"""A real public URDF: the UR5 of ``example-robot-data`` (fixed world/base/tool joints,
zero-mass frames, transmissions), with an uncertain payload on ``tool0``."""

from __future__ import annotations

import importlib.metadata
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

UR5_REL = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
UR5_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")


def _locate_ur5() -> Path:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("the example-robot-data distribution is not installed "
                    "(pip install example-robot-data)", allow_module_level=True)
    path = Path(str(dist.locate_file(UR5_REL)))
    if not path.is_file():
        pytest.skip(f"example-robot-data is installed but has no {UR5_REL}",
                    allow_module_level=True)
    return path


UR5 = _locate_ur5()
pin = pytest.importorskip("pinocchio")

from iacli import load_config, torque_envelope  # noqa: E402
from iacli.cli.main import app  # noqa: E402
from iacli.dynamics.model import build_model  # noqa: E402
from iacli.trajectory import quintic, read_trajectory_csv, trajectory_frame  # noqa: E402

runner = CliRunner()
MASS = (0.0, 5.0)
COM_Z = (0.0, 0.1)
VISCOUS = (0.5, 2.0)
COULOMB = (1.0, 3.0)
ROTOR = (0.0, 0.05)
GRAVITY = (0.0, 0.0, -9.81)


def _urdf_tree() -> ET.Element:
    return ET.parse(UR5).getroot()


def _efforts() -> dict[str, float]:
    """``<limit effort>`` of the movable joints (direct ``<joint>`` children only: the
    ``<transmission>`` elements also contain ``<joint name=...>``)."""
    out = {}
    for j in _urdf_tree().findall("joint"):
        if j.get("type") in ("revolute", "continuous", "prismatic"):
            lim = j.find("limit")
            assert lim is not None
            out[str(j.get("name"))] = float(str(lim.get("effort")))
    return out


def _payload_link() -> str:
    links = {str(lk.get("name")) for lk in _urdf_tree().findall("link")}
    return "tool0" if "tool0" in links else "wrist_3_link"


@pytest.fixture(scope="module")
def cfg_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("ur5")
    eff = _efforts()
    data: dict[str, Any] = {
        "robot": {"urdf": str(UR5), "gravity": list(GRAVITY)},
        "limits": {"torque": {j: [-e, e] for j, e in eff.items()}},
        "motors": {"rotor_inertia": {"all": list(ROTOR)}},
        "friction": {"viscous": {"all": list(VISCOUS)}, "coulomb": {"all": list(COULOMB)}},
        "uncertainty": {"payload": {"name": "gripper", "link": _payload_link(),
                                    "mass": list(MASS), "com": {"z": list(COM_Z)}}},
    }
    p = tmp / "ur5.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def traj_path(cfg_path: Path) -> Path:
    q0 = np.array([0.0, -1.2, 1.0, -1.5, -1.57, 0.3])
    qf = np.array([1.6, -0.4, 2.0, -0.6, 0.8, -1.2])
    traj = quintic(q0, qf, 1.5, 151, UR5_JOINTS)
    p = cfg_path.parent / "quintic.csv"
    trajectory_frame(traj).to_csv(p, index=False)  # type: ignore[attr-defined]
    return p


# --------------------------------------------------------------------------- structure


def test_urdf_efforts_are_the_ur5_ones() -> None:
    assert _efforts() == dict(
        zip(UR5_JOINTS, (150.0, 150.0, 150.0, 28.0, 28.0, 28.0), strict=True))


def test_fixed_world_base_tool_joints_handled(cfg_path: Path) -> None:
    cfg = load_config(cfg_path)
    info = cfg.urdf_info
    assert info.root == "world"
    assert cfg.joints == UR5_JOINTS
    assert cfg.robot.locked == ()
    fixed = {n for n, j in info.joints.items() if j.type == "fixed"}
    assert {"world_joint", "base_link-base_fixed_joint", "ee_fixed_joint",
            "wrist_3_link-tool0_fixed_joint"} <= fixed
    assert len(info.joints) == 10  # transmissions' <joint> references are not joints
    model = build_model(cfg)
    assert model.pin_model.njoints == 7 and model.n == 6
    names = {b.name: b for b in model.bodies}
    # base_link (4 kg) hangs on the world joint: it cannot load any actuator
    assert "base_link" not in names
    assert {"shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
            "wrist_2_link", "wrist_3_link", "gripper"} == set(names)
    g = names["gripper"]
    assert model.chain.names[g.joint] == "wrist_3_joint"
    # the payload frame is pinocchio's tool0 frame in the wrist_3 joint frame
    full = pin.buildModelFromUrdf(str(UR5))
    fr = full.frames[full.getFrameId(_payload_link(), pin.FrameType.BODY)]
    assert full.names[fr.parentJoint] == "wrist_3_joint"
    np.testing.assert_allclose(g.rot, fr.placement.rotation, atol=1e-12)
    np.testing.assert_allclose(g.pos, fr.placement.translation, atol=1e-12)


# --------------------------------------------------------------------------- CLI


def test_check_ur5(cfg_path: Path) -> None:
    res = runner.invoke(app, ["check", str(cfg_path)])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    out = res.stdout
    assert f"joints (6): {', '.join(UR5_JOINTS)}" in out
    for j in UR5_JOINTS:
        assert any(ln.startswith(j) for ln in out.splitlines()), j
    assert "[-150, 150]" in out and "[-28, 28]" in out
    assert "gripper (moves with wrist_3_joint): mass [0, 5] kg" in out


def test_bounds_ur5(cfg_path: Path, traj_path: Path) -> None:
    res = runner.invoke(app, ["bounds", str(cfg_path), "-t", str(traj_path)])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    lines = res.stdout.splitlines()
    assert lines[0] == ",".join(["time"] + [f"{j}/{k}" for j in UR5_JOINTS
                                            for k in ("lower", "upper", "nominal")])
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    assert data.shape == (151, 19)
    lo, hi, nom = data[:, 1::3], data[:, 2::3], data[:, 3::3]
    assert np.all(lo <= nom) and np.all(nom <= hi)
    assert np.all(lo < hi)  # friction/payload uncertainty: never a point
    # sanity: a 5 kg payload at rest keeps the arm well inside its torque ratings
    eff = np.array([_efforts()[j] for j in UR5_JOINTS])
    assert np.all(np.abs(lo) < eff) and np.all(np.abs(hi) < eff)


# --------------------------------------------------------------------------- containment


def _payload_draws(rng: np.random.Generator, size: int) -> np.ndarray:
    """(size, 2) payload (mass, com z): the 4 vertices first, then uniform in the box."""
    vert = np.array([[m, z] for m in MASS for z in COM_Z])
    rand = np.column_stack([rng.uniform(*MASS, size - 4), rng.uniform(*COM_Z, size - 4)])
    return np.vstack([vert, rand])


def test_containment_against_pinocchio(cfg_path: Path, traj_path: Path) -> None:
    """Independent pinocchio model (straight from the URDF) with the payload added as an
    extra inertia at tool0: every draw's torque lies inside the exact envelope."""
    cfg = load_config(cfg_path)
    model = build_model(cfg)
    traj = read_trajectory_csv(traj_path, cfg.joints)
    rng = np.random.default_rng(2024)
    idx = np.unique(np.concatenate([[0, len(traj.time) - 1],
                                    rng.choice(np.arange(1, len(traj.time) - 1), 18,
                                               replace=False)]))
    assert len(idx) == 20
    q, qd, qdd = traj.q[idx], traj.qd[idx], traj.qdd[idx]
    env = torque_envelope(model, q, qd, qdd, method="exact")
    env_ia = torque_envelope(model, q, qd, qdd, method="ianea")

    full = pin.buildModelFromUrdf(str(UR5))
    full.gravity.linear = np.array(GRAVITY)
    order = [full.getJointId(j) for j in UR5_JOINTS]
    v_idx = [full.joints[i].idx_v for i in order]
    fr = full.frames[full.getFrameId(_payload_link(), pin.FrameType.BODY)]
    pj = fr.parentJoint
    base_inertia = full.inertias[pj].copy()
    data = full.createData()

    draws = _payload_draws(rng, 200)
    n = len(UR5_JOINTS)
    visc = rng.uniform(*VISCOUS, (200, n))
    coul = rng.uniform(*COULOMB, (200, n))
    rotor = rng.uniform(*ROTOR, (200, n))
    visc[:4], coul[:4], rotor[:4] = VISCOUS[1], COULOMB[0], ROTOR[1]
    taus = np.empty((len(idx), 200, n))
    for d, (m, cz) in enumerate(draws):
        payload = fr.placement.act(pin.Inertia(m, np.array([0.0, 0.0, cz]), np.zeros((3, 3))))
        full.inertias[pj] = base_inertia + payload
        for s in range(len(idx)):
            qv = np.zeros(full.nq)
            vv = np.zeros(full.nv)
            av = np.zeros(full.nv)
            for k, i in enumerate(order):
                jm = full.joints[i]
                qv[jm.idx_q], vv[jm.idx_v], av[jm.idx_v] = q[s, k], qd[s, k], qdd[s, k]
            rigid = np.asarray(pin.rnea(full, data, qv, vv, av))[v_idx]
            # static friction at rest: any value in [-F_c, F_c]
            sgn = np.where(qd[s] != 0, np.sign(qd[s]), rng.uniform(-1, 1, n))
            taus[s, d] = rigid + rotor[d] * qdd[s] + visc[d] * qd[s] + coul[d] * sgn
    full.inertias[pj] = base_inertia

    lo, hi = env.lower[:, None, :], env.upper[:, None, :]
    tol = 1e-9 * np.maximum(1.0, np.abs(taus))
    below = float(np.max(lo - taus))
    above = float(np.max(taus - hi))
    assert np.all(taus >= lo - tol), below
    assert np.all(taus <= hi + tol), above
    assert np.all(env_ia.lower <= env.lower + 1e-9 * np.maximum(1, np.abs(env.lower)))
    assert np.all(env_ia.upper >= env.upper - 1e-9 * np.maximum(1, np.abs(env.upper)))
    # exactness, loosely: the sampled hull recovers most of the envelope width
    width = env.upper - env.lower
    hull = taus.max(axis=1) - taus.min(axis=1)
    assert np.all(hull >= 0.5 * width), float(np.min(hull / width))


PANDA_REL = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"


def test_panda_as_shipped_with_its_mimic_finger(tmp_path: Path) -> None:
    """The Panda URDF of example-robot-data, unedited (its second finger joint mimics the
    first): with the 7 arm joints actuated and the fingers locked (the mimic one where the
    relation puts it), the envelope contains pinocchio's torque of the full, unreduced model
    (the URDF's nominal robot, inside the box) at the same finger positions."""
    dist = importlib.metadata.distribution("example-robot-data")
    urdf = Path(str(dist.locate_file(PANDA_REL)))
    if not urdf.is_file():
        pytest.skip(f"example-robot-data has no {PANDA_REL}")
    arm = [f"panda_joint{i}" for i in range(1, 8)]
    data = {"robot": {"urdf": str(urdf), "joints": arm,
                      "locked": {"panda_finger_joint1": 0.02}},
            "uncertainty": {"links": {"panda_link7": {"mass": {"scale": [0.8, 1.3]}}}}}
    cfg_p = tmp_path / "panda.yaml"
    cfg_p.write_text(yaml.safe_dump(data, sort_keys=False))
    cfg = load_config(cfg_p)
    assert dict(cfg.robot.locked) == {"panda_finger_joint1": 0.02,
                                      "panda_finger_joint2": 0.02}
    # written back (as iacli calibrate does): the mimic joint's lock is derived, not written
    from iacli.config_write import dump_config

    back = tmp_path / "back.yaml"
    back.write_text(dump_config(cfg, back))
    assert "panda_finger_joint2" not in back.read_text()
    assert load_config(back).robot.locked == cfg.robot.locked
    model = build_model(cfg)
    rng = np.random.default_rng(3)
    q, qd, qdd = (rng.uniform(-1, 1, (20, 7)) for _ in range(3))
    env = torque_envelope(model, q, qd, qdd)
    full = pin.buildModelFromUrdf(str(urdf))      # fingers as independent joints
    fd = full.createData()
    for k in range(20):
        qq = np.concatenate([q[k], [0.02, 0.02]])
        tau = pin.rnea(full, fd, qq, np.concatenate([qd[k], [0, 0]]),
                       np.concatenate([qdd[k], [0, 0]]))[:7]
        tau = tau + 0.003 * qd[k]       # the URDF's <dynamics damping="0.003">: viscous
        slack = 1e-9 * (1 + np.abs(tau))
        assert np.all(env.lower[k] - slack <= tau) and np.all(tau <= env.upper[k] + slack)
    assert np.all(env.upper - env.lower > 0)


ARMS = ("panda_description/urdf/panda.urdf", "panda_description/urdf/panda_collision.urdf",
        "so_arm_description/urdf/so100.urdf", "so_arm_description/urdf/so101.urdf",
        "xarm_description/urdf/xarm7.urdf", "z1_description/urdf/z1.urdf",
        "baxter_description/urdf/baxter.urdf", "asr_twodof_description/urdf/TwoDofs.urdf",
        "double_pendulum_description/urdf/double_pendulum.urdf",
        *(f"ur_description/urdf/{u}" for u in (
            "ur3_robot.urdf", "ur3_gripper.urdf", "ur3_joint_limited_robot.urdf",
            "ur5_robot.urdf", "ur5_gripper.urdf", "ur5_joint_limited_robot.urdf",
            "ur10_robot.urdf", "ur10_joint_limited_robot.urdf")))
ROBOTS_REL = "cmeel.prefix/share/example-robot-data/robots"


@pytest.mark.parametrize("rel", ARMS)
def test_every_shipped_arm_loads_as_is(tmp_path: Path, rel: str) -> None:
    """Every arm URDF example-robot-data ships, unedited, with the default config (every
    independent joint actuated; grippers' mimic fingers locked): the envelope of the
    point box equals pinocchio's torque of the full model at the locked positions, plus the
    URDF's damping and friction."""
    urdf = Path(str(importlib.metadata.distribution("example-robot-data").locate_file(
        f"{ROBOTS_REL}/{rel}")))
    if not urdf.is_file():
        pytest.skip(f"example-robot-data has no {rel}")
    cfg_p = tmp_path / "arm.yaml"
    cfg_p.write_text(yaml.safe_dump({"robot": {"urdf": str(urdf)}}))
    cfg = load_config(cfg_p)
    model = build_model(cfg)
    rng = np.random.default_rng(5)
    q = rng.uniform(-1, 1, (6, cfg.n))
    qd = rng.uniform(0.2, 1, (6, cfg.n)) * rng.choice([-1.0, 1.0], (6, cfg.n))
    qdd = rng.uniform(-1, 1, (6, cfg.n))
    env = torque_envelope(model, q, qd, qdd)
    full = pin.buildModelFromUrdf(str(urdf))
    fd = full.createData()
    locked = dict(cfg.robot.locked)
    info = cfg.urdf_info
    for k in range(6):
        qq, vv, aa = pin.neutral(full), np.zeros(full.nv), np.zeros(full.nv)
        for i in range(1, full.njoints):
            nm, jm = full.names[i], full.joints[i]
            val = q[k, cfg.joints.index(nm)] if nm in cfg.joints else locked[nm]
            if jm.nq == 2:
                qq[jm.idx_q:jm.idx_q + 2] = np.cos(val), np.sin(val)
            else:
                qq[jm.idx_q] = val
            if nm in cfg.joints:
                vv[jm.idx_v] = qd[k, cfg.joints.index(nm)]
                aa[jm.idx_v] = qdd[k, cfg.joints.index(nm)]
        tau_full = pin.rnea(full, fd, qq, vv, aa)
        for c, nm in enumerate(cfg.joints):
            j = info.joints[nm]
            tau = (tau_full[full.joints[full.getJointId(nm)].idx_v] + j.damping * qd[k, c]
                   + j.friction * np.sign(qd[k, c]))
            slack = 1e-9 * (1 + abs(tau))
            assert env.lower[k, c] - slack <= tau <= env.upper[k, c] + slack, (nm, k)


def test_xacro_and_empty_urdfs_say_what_to_do(tmp_path: Path) -> None:
    from iacli.errors import ConfigError

    xacro = tmp_path / "arm.urdf.xacro"
    xacro.write_text('<robot name="a" xmlns:xacro="http://wiki.ros.org/xacro">\n'
                     '  <xacro:macro name="m"><link name="x"/></xacro:macro>\n</robot>\n')
    empty = tmp_path / "empty.urdf"
    empty.write_text('<robot name="e" xmlns:xacro="http://wiki.ros.org/xacro"></robot>\n')
    for urdf, needle in ((xacro, "a xacro file, not a URDF: expand it first (xacro "
                                 "arm.urdf.xacro > robot.urdf)"),
                         (empty, "the robot has no <link>")):
        cfg_p = tmp_path / "c.yaml"
        cfg_p.write_text(yaml.safe_dump({"robot": {"urdf": str(urdf)}}))
        with pytest.raises(ConfigError, match=re.escape(needle)):
            load_config(cfg_p)
