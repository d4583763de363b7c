"""Human-readable summary of a configuration (``iacli check``)."""

from __future__ import annotations

import numpy as np

from iacli.config import INERTIA_KEYS, Interval
from iacli.dynamics.model import RobotModel


def _iv(a: tuple[float, float] | Interval) -> str:
    lo, hi = (a.lo, a.hi) if isinstance(a, Interval) else a
    return f"{lo:g}" if lo == hi else f"[{lo:g}, {hi:g}]"


def config_summary(model: RobotModel) -> str:
    cfg = model.config
    jb = model.joint_box
    lines = [f"config: {cfg.path}", f"urdf: {cfg.robot.urdf}",
             f"joints ({cfg.n}): {', '.join(cfg.joints)}"]
    if cfg.robot.locked:
        lines.append("locked: " + ", ".join(f"{j}={v:g}" for j, v in cfg.robot.locked))
    lines.append(f"gravity: {list(cfg.robot.gravity)} m/s^2")
    lim = cfg.limits
    if lim.torque is None and lim.current is None:
        lines.append("limits: none (needed by scale)")
    header = f"{'joint':<24}{'torque limit':>16}{'current limit':>16}{'N·m/A':>10}" \
             f"{'rotor':>14}{'viscous':>16}{'coulomb':>18}{'disturbance':>16}{'qdd error':>16}"
    lines.append(header)
    for k, j in enumerate(cfg.joints):
        i = model.perm[k]
        tl = _iv(lim.torque[k]) if lim.torque else "-"
        cl = _iv(lim.current[k]) if lim.current else "-"
        tpa = _iv((jb.torque_per_amp[i, 0], jb.torque_per_amp[i, 1])) \
            if jb.torque_per_amp is not None else "-"
        lines.append(
            f"{j:<24}{tl:>16}{cl:>16}{tpa:>10}{_iv(tuple(jb.rotor[i])):>14}"
            f"{_iv(tuple(jb.viscous[i])):>16}{_iv(tuple(jb.coulomb[i])):>18}"
            f"{_iv(tuple(jb.disturbance[i])):>16}{_iv(tuple(jb.accel_error[i])):>16}")
    extra = [(j, k) for k, j in enumerate(cfg.joints)
             if any(v != 0 for v in (*jb.coulomb_extra[model.perm[k]],
                                     *jb.band[model.perm[k]]))]
    for j, k in extra:
        i = model.perm[k]
        lines.append(f"  {j}: coulomb_extra {_iv(tuple(jb.coulomb_extra[i]))} N·m, "
                     f"zero_velocity_band {_iv(tuple(jb.band[i]))} rad/s")
    unc = model.uncertain_bodies
    lines.append(f"uncertain bodies ({len(unc)}):" if unc else
                 "uncertain bodies: none (rigid-body model exact)")
    names = {b.name: b for b in model.bodies}
    for b in unc:
        joint = model.chain.names[b.joint]
        lines.append(f"  {b.name} (moves with {joint}): mass {_iv(b.mass)} kg "
                     f"(nominal {b.mass_nom:g})")
        lines.append("    com [m]: " + ", ".join(
            f"{a} {_iv((b.com[k, 0], b.com[k, 1]))}" for k, a in enumerate("xyz")))
        if b.ic_box is None:
            assert b.inertia_scale is not None
            lines.append(f"    inertia about COM: {_iv(b.inertia_scale)} x URDF value")
        else:
            lines.append("    inertia about COM [kg·m^2]: " + ", ".join(
                f"{k} {_iv((b.ic_box[e, 0], b.ic_box[e, 1]))}"
                for e, k in enumerate(INERTIA_KEYS)))
    n_unc = sum(1 for b in unc for k in range(3) if b.com[k, 0] < b.com[k, 1]) \
        + sum(1 for b in unc if not b.mass.is_point) \
        + sum(1 for b in unc if b.inertia_scale is not None and not b.inertia_scale.is_point) \
        + sum(int(np.sum(b.ic_box[:, 0] < b.ic_box[:, 1])) for b in unc if b.ic_box is not None)
    n_joint = sum(int(a[i, 0] < a[i, 1]) for a in (jb.rotor, jb.viscous, jb.coulomb,
                                                     jb.coulomb_extra, jb.band,
                                                     jb.disturbance, jb.accel_error)
                  for i in range(model.n))
    lines.append(f"box: {n_unc} uncertain body parameters (mass, COM, inertia), {n_joint} "
                 f"uncertain joint terms; {len(model.bodies) - len(unc)} of {len(names)} "
                 "bodies nominal")
    d = model.config.detection
    f = d.filter
    filt = ("none" if f.kind == "none" else
            f"moving average {f.window_s:g} s" if f.kind == "moving_average" else
            f"{f.kind} order {f.order} at {f.cutoff_hz:g} Hz")
    lines.append(f"detection: signal {d.signal}, acceleration {d.acceleration}, filter {filt}, "
                 f"merge gap {d.merge_gap:g} s, time source {d.time_source}")
    return "\n".join(lines)
