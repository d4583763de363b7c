"""Rigid-body parameter algebra shared by the engines (pure numpy, no pinocchio).

Standard (linear) inertial parameters of a body in a frame ``F`` are the 10-vector
``pi = [m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` with the inertia taken about
the origin of ``F`` (pinocchio's ``Inertia.toDynamicParameters`` order). Units: kg,
kg·m, kg·m^2.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def sym_from6(v: FloatArray) -> FloatArray:
    """3x3 symmetric matrix from ``(xx, xy, yy, xz, yz, zz)`` (shape ``(..., 6)``)."""
    xx, xy, yy, xz, yz, zz = (v[..., k] for k in range(6))
    return np.stack([
        np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)
    ], -2)


def six_from_sym(m: FloatArray) -> FloatArray:
    """``(xx, xy, yy, xz, yz, zz)`` of a 3x3 (symmetric) matrix, shape ``(..., 6)``."""
    return np.stack([m[..., 0, 0], m[..., 0, 1], m[..., 1, 1], m[..., 0, 2], m[..., 1, 2],
                     m[..., 2, 2]], -1)


def barycentric_to_pi(mass: float, com: FloatArray, ic6: FloatArray) -> FloatArray:
    """Standard parameters from mass (kg), COM (3,) (m) and inertia about the COM (6,)."""
    c = np.asarray(com, dtype=float)
    steiner = mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    return np.concatenate([[mass], mass * c, np.asarray(ic6, dtype=float)
                           + six_from_sym(steiner)])


def transform_pi(rot: FloatArray, pos: FloatArray, pi: FloatArray) -> FloatArray:
    """Parameters of a body given in frame ``L`` re-expressed in frame ``J``.

    ``rot`` (3, 3) and ``pos`` (3,) are the orientation and origin of ``L`` in ``J``.
    Linear in ``pi``.
    """
    m = pi[0]
    h = rot @ pi[1:4]
    io = rot @ sym_from6(pi[4:10]) @ rot.T
    eye = np.eye(3)
    io = io + 2.0 * np.dot(pos, h) * eye - np.outer(h, pos) - np.outer(pos, h)
    io = io + m * (np.dot(pos, pos) * eye - np.outer(pos, pos))
    return np.concatenate([[m], h + m * pos, six_from_sym(io)])


def transform_matrix(rot: FloatArray, pos: FloatArray) -> FloatArray:
    """The (10, 10) matrix ``T`` with ``transform_pi(rot, pos, pi) == T @ pi``."""
    return np.stack([transform_pi(rot, pos, e) for e in np.eye(10)], axis=1)


def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrix ``S(v)`` with ``S(v) w = v x w``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
