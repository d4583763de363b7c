"""``scale``: the robust uniform factor of a trajectory and, on request, its robust TOPP
retiming, as one :class:`ScaleRun` (rendered by :mod:`iacli.reports.scale_report`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from iacli.errors import ConfigError

if TYPE_CHECKING:
    from iacli.config import Config
    from iacli.dynamics.model import RobotModel
    from iacli.scaling.topp import ToppResult
    from iacli.scaling.uniform import UniformResult
    from iacli.trajectory import Trajectory

ScaleMethod = Literal["exact", "split", "topp"]


@dataclass(frozen=True)
class ScaleInput:
    """The motion to scale: ``trajectory`` (samples, configured joint order), where it came
    from (``source``: the CSV path or ``config trajectory: KIND``), the files a report names
    (``inputs``) and whether it is the config's polynomial (guaranteed slab by slab)."""

    config: Config
    trajectory: Trajectory
    source: str
    inputs: dict[str, Path]
    polynomial: bool


@dataclass(frozen=True)
class ScaleRun:
    """What ``scale`` computed: the uniform result, the TOPP result (method ``topp``) and
    the output motion (uniformly scaled, or the TOPP retiming)."""

    input: ScaleInput
    model: RobotModel
    uniform: UniformResult
    topp: ToppResult | None
    scaled: Trajectory


def scale_input(cfg: Config, config_path: Path, trajectory: Path | None) -> ScaleInput:
    """The motion of ``trajectory`` (a CSV), else of ``cfg``'s ``trajectory:`` section;
    :class:`ConfigError` if there is neither, or if ``cfg`` has no limits."""
    from iacli.trajectory import read_trajectory_csv, waypoint_trajectory

    cfg.require_limits("scale")
    inputs = {"config": config_path, "urdf": cfg.robot.urdf}
    if trajectory is not None:
        traj = read_trajectory_csv(trajectory, cfg.joints)
        source = str(trajectory)
        inputs["trajectory"] = trajectory
    elif cfg.trajectory is not None:
        sp = cfg.trajectory
        traj = waypoint_trajectory(sp.waypoints, sp.durations, cfg.joints,
                                   samples=sp.samples, dt=sp.dt)
        source = f"config trajectory: {sp.kind}"
    else:
        raise ConfigError(f"{config_path}: trajectory: missing (add a trajectory: section or "
                          "pass --trajectory)")
    return ScaleInput(cfg, traj, source, inputs, polynomial=trajectory is None)


def run_scale(job: ScaleInput, method: ScaleMethod) -> ScaleRun:
    """Build the model, find the largest robust uniform factor (``split``: the paper's
    split form; ``exact`` and ``topp``: the exact envelope) and with ``topp`` retime the
    path. Raises :class:`~iacli.scaling.uniform.InfeasibleError` when no speed is safe."""
    from iacli.dynamics.model import build_model
    from iacli.scaling.uniform import scaled_trajectory, slab_rows, uniform_scale
    from iacli.trajectory import waypoint_slabs

    cfg, traj = job.config, job.trajectory
    model = build_model(cfg)
    rows = None
    if job.polynomial and cfg.trajectory is not None:
        # a polynomial: guarantee the whole time interval, slab by slab
        rows = slab_rows(model, traj, waypoint_slabs(cfg.trajectory.waypoints,
                                                     cfg.trajectory.durations, traj.time))
    res = uniform_scale(model, traj, "split" if method == "split" else "exact", rows=rows)
    if method != "topp":
        return ScaleRun(job, model, res, None, scaled_trajectory(traj, res.c))
    from iacli.scaling.topp import topp_scale

    tres = topp_scale(model, traj, res.c)
    return ScaleRun(job, model, res, tres, tres.trajectory)
