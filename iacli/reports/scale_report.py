"""Reports of ``iacli scale``: a JSON-ready dict and a readable table."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from iacli.dynamics.model import RobotModel
from iacli.io.hashing import sha256_path
from iacli.scaling.uniform import UniformResult
from iacli.trajectory import Trajectory

if TYPE_CHECKING:
    from iacli.app.scale import ScaleRun
    from iacli.scaling.topp import ToppResult


def _current_margin(model: RobotModel, k: int, margin: float) -> float | None:
    """A torque margin (N·m) of configured joint ``k`` in A, where a current limit binds."""
    i = model.perm[k]
    kt = model.joint_box.torque_per_amp
    if kt is None or model.config.limits.current is None:
        return None
    # conservative: a positive margin divided by the largest, a negative by the smallest k
    return float(margin / (kt[i, 1] if margin >= 0 else kt[i, 0]))


def scale_report(model: RobotModel, res: UniformResult, inputs: dict[str, Path],
                 trajectory_source: str, n_samples: int) -> dict[str, Any]:
    """The content of report.json."""
    cfg = model.config
    joints = list(cfg.joints)

    def margins(m: Any) -> list[dict[str, Any]]:
        out = []
        for k, j in enumerate(joints):
            entry: dict[str, Any] = {"joint": j, "torque_margin": m.per_joint[k]}
            cm = _current_margin(model, k, m.per_joint[k])
            if cm is not None:
                entry["current_margin"] = cm
            out.append(entry)
        return out

    crit = res.margins
    i = cfg.joints.index(crit.joint)
    return {
        "command": "scale",
        "method": res.method,
        "guarantee": {
            "kind": res.guarantee,
            "text": ("every torque of every parameter vector in the box is within the limits "
                     + (f"over the whole motion ({n_samples - 1} time slabs, interval-bounded)"
                        if res.guarantee == "time-slabs" else
                        f"at the {n_samples} samples of the path (not between them)")
                     + ", for every factor in (0, c]"),
        },
        "c": res.c,
        "c_split": res.c_split,
        "c_nominal": None if not np.isfinite(res.c_nominal) else res.c_nominal,
        "robust_over_nominal": (res.c / res.c_nominal) if np.isfinite(res.c_nominal) else None,
        "duration": {"before": res.duration, "after": res.scaled_duration,
                     "nominal": (res.duration / res.c_nominal
                                 if np.isfinite(res.c_nominal) else None)},
        "critical": ({"joint": crit.joint, "side": crit.side,
                      "limit": res.limit_source[model.perm[i]],
                      "time": crit.time, "time_scaled": crit.time / res.c,
                      "torque_margin": crit.per_joint[i]} if res.kinematic is None else
                     {"joint": res.kinematic[0], "side": "either",
                      "limit": res.kinematic[1], "time": res.kinematic[2],
                      "time_scaled": res.kinematic[2] / res.c, "torque_margin": None}),
        "c_kinematic": res.c_kinematic if np.isfinite(res.c_kinematic) else None,
        "margins_at_c": margins(res.margins),
        "margins_at_nominal_c": margins(res.margins_at_nominal_c),
        "trajectory": {"source": trajectory_source, "samples": n_samples},
        "inputs": {name: {"path": str(p), "sha256": sha256_path(p)}
                   for name, p in inputs.items()},
        "envelope_evaluations": res.evaluations,
    }


def scale_document(run: ScaleRun) -> dict[str, Any]:
    """report.json (and ``--format json``) of a feasible :class:`~iacli.app.scale.ScaleRun`:
    :func:`scale_report`, and with TOPP its ``topp`` section and the retimed duration."""
    job = run.input
    rep = {"feasible": True, **scale_report(run.model, run.uniform, job.inputs, job.source,
                                            len(job.trajectory.time))}
    if run.topp is not None:
        rep["method"] = "topp"
        rep["topp"] = topp_section(run.topp)
        rep["duration"]["after"] = run.topp.trajectory.duration
    return rep


def topp_section(tres: ToppResult) -> dict[str, Any]:
    """The ``topp`` section of report.json."""
    return {
        "duration": tres.trajectory.duration,
        "duration_topp": tres.duration_topp,
        "uniform_duration": tres.uniform_duration,
        "over_uniform": tres.trajectory.duration / tres.uniform_duration,
        "used_uniform": tres.used_uniform,
        "max_torque_over_limit": None if tres.used_uniform else tres.max_ratio,
        "recheck_samples": tres.recheck_samples,
        "gridpoints": tres.gridpoints,
        "iterations": tres.iterations,
        "guarantee": "the retimed motion is re-checked with the exact envelope at "
                     f"{tres.recheck_samples} dense samples" if not tres.used_uniform
                     else "TOPP was not faster: the robust uniform result is kept",
    }


def scale_table(rep: dict[str, Any]) -> str:
    """Readable summary of :func:`scale_report`."""
    d = rep["duration"]
    nom = rep["c_nominal"]
    nom_c = f"{nom:.4f}" if nom else "-"
    nom_d = f"{d['nominal']:.3f}" if d["nominal"] else "-"
    split_d = d["before"] / rep["c_split"]
    uniform = "uniform factors" if rep["method"] == "topp" else "guarantee"
    lines = [
        f"method: {rep['method']}; {uniform}: {rep['guarantee']['text']}",
        "",
        f"{'':<24}{'nominal model':>16}{'robust (split)':>16}{'robust':>12}",
        f"{'factor c':<24}{nom_c:>16}{rep['c_split']:>16.4f}{rep['c']:>12.4f}",
        f"{'duration [s]':<24}{nom_d:>16}{split_d:>16.3f}{d['before'] / rep['c']:>12.3f}   "
        f"(unscaled {d['before']:.3f})",
    ]
    if rep["robust_over_nominal"]:
        lines.append(f"robust / nominal: {rep['robust_over_nominal']:.3f}")
    if "topp" in rep:
        tp = rep["topp"]
        if tp["used_uniform"]:
            lines.append("topp: not faster than robust uniform scaling; uniform result kept")
        else:
            lines.append(f"topp (robust, time-optimal): duration {tp['duration']:.3f} s = "
                         f"{tp['over_uniform']:.3f} x robust uniform; max torque/limit "
                         f"{tp['max_torque_over_limit']:.6f} at {tp['recheck_samples']} "
                         "dense samples")
    c = rep["critical"]
    lines += [
        f"critical: {c['joint']}, {c['side']} {c['limit']} limit, at t = {c['time']:.4g} s "
        f"(scaled {c['time_scaled']:.4g} s)",
        "",
        "worst margin per joint under the box (negative = limit exceeded):",
        f"{'joint':<24}{'at robust c':>16}{'at nominal c':>16}",
    ]
    for a, b in zip(rep["margins_at_c"], rep["margins_at_nominal_c"], strict=True):
        def fmt(e: dict[str, Any]) -> str:
            s = f"{e['torque_margin']:.3f} N·m"
            return s if "current_margin" not in e else f"{e['current_margin']:.3f} A"
        lines.append(f"{a['joint']:<24}{fmt(a):>16}{fmt(b):>16}")
    return "\n".join(lines)


def write_scale_markdown(out: Path, model: RobotModel, traj: Trajectory, scaled: Trajectory,
                         res: UniformResult, rep: dict[str, Any]) -> None:
    """report.md and torques.png: the envelope of the scaled motion under the box against
    the limits, at the robust and at the nominal factor."""
    from iacli.dynamics.envelope import torque_envelope
    from iacli.io.atomic import atomic_open
    from iacli.reports.plots import torque_figure
    from iacli.scaling.uniform import scaled_trajectory

    cfg = model.config
    unit = "current" if cfg.limits.current is not None else "torque"
    ylabel = "A" if unit == "current" else "N·m"
    lims = cfg.limits.current if unit == "current" else cfg.limits.torque
    assert lims is not None
    limits = np.array([[iv.lo, iv.hi] for iv in lims])
    robust = torque_envelope(model, scaled.q, scaled.qd, scaled.qdd, unit=unit)  # type: ignore[arg-type]
    nom_traj = (scaled_trajectory(traj, res.c_nominal) if np.isfinite(res.c_nominal)
                else scaled)
    nominal = torque_envelope(model, nom_traj.q, nom_traj.qd, nom_traj.qdd, unit=unit)  # type: ignore[arg-type]
    torque_figure(out / "torques.png", scaled.time, (robust.lower, robust.upper),
                  nom_traj.time, (nominal.lower, nominal.upper), limits, cfg.joints, ylabel)
    lines = ["# iacli scale report", "", "```text", scale_table(rep), "```", "",
             f"![envelopes of the scaled motion under the box, against the {unit} limits]"
             "(torques.png)", "",
             "Blue: the envelope (every parameter vector of the box) of the motion scaled "
             "with the robust result; red: the same box with the traditional nominal-model "
             "factor. Dashed: the limits.", "",
             "Inputs (SHA-256):", ""]
    for name, info in rep["inputs"].items():
        lines.append(f"- {name}: `{info['path']}` `{info['sha256']}`")
    with atomic_open(out / "report.md") as fh:
        fh.write("\n".join(lines) + "\n")


def write_scale_files(out: Path, run: ScaleRun, rep: dict[str, Any]) -> None:
    """``out``/report.json (``rep``: :func:`scale_document`), trajectory.csv (the scaled
    motion, full precision), report.md and torques.png; ``out`` is created if missing."""
    import json

    from iacli.io.atomic import atomic_open
    from iacli.trajectory import trajectory_frame

    out.mkdir(parents=True, exist_ok=True)
    with atomic_open(out / "report.json") as fh:
        json.dump(rep, fh, indent=2)
        fh.write("\n")
    frame = trajectory_frame(run.scaled)
    with atomic_open(out / "trajectory.csv") as fh:
        frame.to_csv(fh, index=False, float_format="%.17g")  # type: ignore[attr-defined]
    write_scale_markdown(out, run.model, run.input.trajectory, run.scaled, run.uniform, rep)
