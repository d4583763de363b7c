"""``iacli bounds``: the guaranteed torque (or current) envelope along a trajectory, as CSV."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Annotated

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import ConfigArg, MethodChoice, UnitChoice, VerboseOpt, set_verbosity

app = typer.Typer()


@app.command()
@handle_errors
def bounds(
    config: ConfigArg,
    trajectory: Annotated[Path, typer.Option("--trajectory", "-t", show_default=False,
                                             metavar="TRAJ.csv",
                                             help="Trajectory CSV (docs/trajectory-csv.md).")],
    method: Annotated[MethodChoice, typer.Option(
        help="exact: tightest bounds for the box; ianea: the paper's interval "
        "Newton-Euler.")] = MethodChoice.exact,
    unit: Annotated[UnitChoice, typer.Option(
        help="torque (N·m, N) or current (A, needs motors.torque_per_amp).")
    ] = UnitChoice.torque,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="FILE",
        help="Write the CSV here (atomically) instead of stdout.")] = None,
    verbose: VerboseOpt = False,
) -> None:
    """Guaranteed lower/upper (and nominal) torque per joint along a trajectory.

    Writes CSV: time, then <joint>/lower, <joint>/upper, <joint>/nominal per joint.
    """
    set_verbosity(verbose)
    from iacli.config import load_config
    from iacli.dynamics.envelope import torque_envelope
    from iacli.dynamics.model import build_model
    from iacli.io.atomic import atomic_open
    from iacli.io.guard import refuse_overwrite
    from iacli.reports.bounds_csv import write_bounds_csv
    from iacli.trajectory import read_trajectory_csv

    cfg = load_config(config)
    if out is not None:
        refuse_overwrite("--out", out, (config, cfg.robot.urdf, trajectory))
    if unit is UnitChoice.current:
        cfg.require_torque_per_amp("--unit current")
    traj = read_trajectory_csv(trajectory, cfg.joints)
    model = build_model(cfg)
    env = torque_envelope(model, traj.q, traj.qd, traj.qdd, method=method.value,
                          unit=unit.value)
    logging.getLogger("iacli").info("%d samples, method %s, unit %s", len(traj.time),
                                    method.value, unit.value)
    if out is None:
        write_bounds_csv(sys.stdout, traj.time, env)
    else:
        with atomic_open(out) as fh:
            write_bounds_csv(fh, traj.time, env)
