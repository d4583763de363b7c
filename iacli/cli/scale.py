"""``iacli scale``: the largest robust uniform speed factor, or a robust TOPP retiming."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import ConfigArg, OutputFormat, ScaleMethod, VerboseOpt, set_verbosity

app = typer.Typer()


@app.command()
@handle_errors
def scale(
    config: ConfigArg,
    trajectory: Annotated[Path | None, typer.Option(
        "--trajectory", "-t", metavar="TRAJ.csv",
        help="Trajectory CSV; default: the config's trajectory: section.")] = None,
    method: Annotated[ScaleMethod, typer.Option(
        help="exact: largest uniform factor for the exact envelope; split: the paper's "
        "c^2[tau_a] + c[tau_b] + [tau_p] with the correct root rule; topp: robust "
        "time-optimal retiming of the same path (TOPP-RA).")] = ScaleMethod.EXACT,
    fmt: Annotated[OutputFormat, typer.Option("--format", help="stdout format.")
                   ] = OutputFormat.table,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR",
        help="Write report.json, trajectory.csv (the scaled motion), report.md and "
        "torques.png here.")] = None,
    verbose: VerboseOpt = False,
) -> None:
    """Largest uniform speed factor c that keeps every torque within the limits for the
    whole parameter box (q_new(t) = q(c t); c > 1 speeds up).

    Exit codes: 0 success, 1 infeasible at any speed, 2 bad input.
    """
    set_verbosity(verbose)
    import json

    from iacli.config import load_config
    from iacli.dynamics.model import build_model
    from iacli.errors import ConfigError, UsageError
    from iacli.io.atomic import atomic_open
    from iacli.reports.scale_report import scale_report, scale_table
    from iacli.scaling.uniform import (
        InfeasibleError,
        scaled_trajectory,
        slab_rows,
        uniform_scale,
    )
    from iacli.trajectory import (
        read_trajectory_csv,
        trajectory_frame,
        waypoint_slabs,
        waypoint_trajectory,
    )

    cfg = load_config(config)
    cfg.require_limits("scale")
    inputs = {"config": config, "urdf": cfg.robot.urdf}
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
        raise ConfigError(f"{config}: trajectory: missing (add a trajectory: section or "
                          "pass --trajectory)")
    if out is not None and not out.is_dir():
        if out.exists():
            raise UsageError(f"{out}: --out must be a directory")
        out.mkdir(parents=True)
    model = build_model(cfg)
    rows = None
    if trajectory is None and cfg.trajectory is not None:
        # a polynomial: guarantee the whole time interval, slab by slab
        rows = slab_rows(model, traj, waypoint_slabs(cfg.trajectory.waypoints,
                                                     cfg.trajectory.durations, traj.time))
    try:
        res = uniform_scale(model, traj, "split" if method is ScaleMethod.SPLIT else "exact",
                            rows=rows)
    except InfeasibleError as exc:
        if fmt is OutputFormat.json:
            typer.echo(json.dumps({"command": "scale", "feasible": False, "message": str(exc),
                                   "joint": exc.joint, "time": exc.time,
                                   "excess": exc.excess}, indent=2))
        raise      # handle_errors: "iacli: MESSAGE" on stderr, exit 1 (InfeasibleError)
    rep = {"feasible": True, **scale_report(model, res, inputs, source, len(traj.time))}
    out_traj = scaled_trajectory(traj, res.c)
    if method is ScaleMethod.TOPP:
        from iacli.scaling.topp import topp_scale

        tres = topp_scale(model, traj, res.c)
        out_traj = tres.trajectory
        rep["method"] = "topp"
        rep["topp"] = {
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
        rep["duration"]["after"] = tres.trajectory.duration
    if fmt is OutputFormat.json:
        typer.echo(json.dumps(rep, indent=2))
    else:
        typer.echo(scale_table(rep))
    if out is not None:
        with atomic_open(out / "report.json") as fh:
            json.dump(rep, fh, indent=2)
            fh.write("\n")
        frame = trajectory_frame(out_traj)
        with atomic_open(out / "trajectory.csv") as fh:
            frame.to_csv(fh, index=False, float_format="%.17g")  # type: ignore[attr-defined]
        from iacli.reports.scale_report import write_scale_markdown

        write_scale_markdown(out, model, traj, out_traj, res, rep)
