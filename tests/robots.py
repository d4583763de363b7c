"""Test helpers: random kinematic chains as URDF files, configs, and parameter sampling."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
LWA4P_URDF = ROOT / "samples" / "lwa4p" / "lwa4p.urdf"


def _fmt(v: Any) -> str:
    return " ".join(f"{x:.17g}" for x in np.atleast_1d(v))


def random_inertia(rng: np.random.Generator) -> np.ndarray:
    """A physically consistent inertia about the COM (3, 3)."""
    d = rng.uniform(0.2, 1.0, 3)
    p = np.array([d[1] + d[2], d[0] + d[2], d[0] + d[1]]) * rng.uniform(0.005, 0.05)
    a = rng.normal(size=3)
    ang = np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]) / ang
    r = np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * k @ k
    return r @ np.diag(p) @ r.T


def random_chain_urdf(rng: np.random.Generator, n_movable: int, *, fixed_every: int = 3,
                      prismatic_prob: float = 0.2, continuous_prob: float = 0.15) -> str:
    """A serial chain with mixed axes (x, y, z, unaligned, negative), revolute, continuous
    and prismatic joints, and fixed joints carrying links with mass in between."""
    links = ['<link name="base"/>']
    joints = []
    parent = "base"
    count = 0
    k = 0
    while count < n_movable:
        k += 1
        name = f"l{k}"
        fixed = fixed_every and k % fixed_every == 0
        if fixed:
            jtype = "fixed"
        else:
            u = rng.uniform()
            jtype = ("prismatic" if u < prismatic_prob else
                     "continuous" if u < prismatic_prob + continuous_prob else "revolute")
        choice = rng.integers(0, 5)
        axis = ([np.eye(3)[rng.integers(0, 3)], -np.eye(3)[rng.integers(0, 3)]][choice % 2]
                if choice < 4 else rng.normal(size=3))
        axis = axis / np.linalg.norm(axis)
        xyz = rng.uniform(-0.3, 0.3, 3)
        rpy = rng.uniform(-np.pi, np.pi, 3)
        m = rng.uniform(0.2, 3.0)
        com = rng.uniform(-0.1, 0.1, 3)
        ic = random_inertia(rng)
        irpy = rng.uniform(-1, 1, 3)
        links.append(
            f'<link name="{name}"><inertial><origin xyz="{_fmt(com)}" rpy="{_fmt(irpy)}"/>'
            f'<mass value="{m:.17g}"/><inertia ixx="{ic[0,0]:.17g}" ixy="{ic[0,1]:.17g}" '
            f'ixz="{ic[0,2]:.17g}" iyy="{ic[1,1]:.17g}" iyz="{ic[1,2]:.17g}" '
            f'izz="{ic[2,2]:.17g}"/></inertial></link>')
        lim = "" if jtype in ("fixed", "continuous") else \
            '<limit lower="-3" upper="3" effort="100" velocity="3"/>'
        ax = "" if jtype == "fixed" else f'<axis xyz="{_fmt(axis)}"/>'
        joints.append(
            f'<joint name="j{k}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{name}"/><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>{ax}{lim}'
            f'</joint>')
        parent = name
        if not fixed:
            count += 1
    return '<?xml version="1.0"?>\n<robot name="chain">\n' + "\n".join(links + joints) \
        + "\n</robot>\n"


def write_config(tmp: Path, data: dict[str, Any], name: str = "cfg.yaml") -> Path:
    p = tmp / name
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def random_motion(rng: np.random.Generator, t: int, n: int, *, qd_zero_frac: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = rng.uniform(-np.pi, np.pi, (t, n))
    qd = rng.uniform(-2.0, 2.0, (t, n))
    if qd_zero_frac:
        qd[rng.uniform(size=(t, n)) < qd_zero_frac] = 0.0
    qdd = rng.uniform(-5.0, 5.0, (t, n))
    return q, qd, qdd


def pick(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, size: int,
         vertex_frac: float = 0.5) -> np.ndarray:
    """``size`` samples in the box [lo, hi] (arrays of equal shape): a fraction at random
    vertices, the rest uniform. Returns (size, *lo.shape)."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    u = rng.uniform(size=(size, *lo.shape))
    vert = rng.uniform(size=size) < vertex_frac
    u[vert] = np.round(u[vert])
    return lo + u * (hi - lo)


def star_urdf(rng: np.random.Generator, branches: int) -> str:
    """A hub on a z joint carrying ``branches`` one-joint arms (a tree: the mass-matrix
    entries between two arms are exactly zero)."""
    links = ['<link name="base"/>',
             '<link name="hub"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" '
             'iyy="0.1" iyz="0" izz="0.1"/></inertial></link>']
    lim = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
    joints = ['<joint name="j0" type="revolute"><parent link="base"/><child link="hub"/>'
              f'<axis xyz="0 0 1"/>{lim}</joint>']
    for k in range(branches):
        ic = random_inertia(rng)
        links.append(
            f'<link name="b{k}"><inertial><origin xyz="{_fmt(rng.uniform(-.1, .1, 3))}"/>'
            f'<mass value="1"/><inertia ixx="{ic[0, 0]:.17g}" ixy="{ic[0, 1]:.17g}" '
            f'ixz="{ic[0, 2]:.17g}" iyy="{ic[1, 1]:.17g}" iyz="{ic[1, 2]:.17g}" '
            f'izz="{ic[2, 2]:.17g}"/></inertial></link>')
        joints.append(
            f'<joint name="jb{k}" type="revolute"><parent link="hub"/><child link="b{k}"/>'
            f'<origin xyz="{_fmt(rng.uniform(-.3, .3, 3))}" rpy="{_fmt(rng.uniform(-3, 3, 3))}"/>'
            f'<axis xyz="1 0 0"/>{lim}</joint>')
    return '<?xml version="1.0"?>\n<robot name="star">\n' + "\n".join(links + joints) \
        + "\n</robot>\n"
