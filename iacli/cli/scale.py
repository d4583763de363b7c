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

    from iacli.app.scale import run_scale, scale_input
    from iacli.config import load_config
    from iacli.errors import UsageError
    from iacli.io.atomic import atomic_open
    from iacli.io.guard import refuse_overwrite
    from iacli.reports.scale_report import scale_document, scale_table, write_scale_markdown
    from iacli.scaling.uniform import InfeasibleError
    from iacli.trajectory import trajectory_frame

    cfg = load_config(config)
    if out is not None:
        refuse_overwrite("--out", out, (config, cfg.robot.urdf, trajectory),
                         ("report.json", "report.md", "trajectory.csv", "torques.png"))
    job = scale_input(cfg, config, trajectory)
    if out is not None and not out.is_dir():
        if out.exists():
            raise UsageError(f"{out}: --out must be a directory")
        out.mkdir(parents=True)
    try:
        run = run_scale(job, method.value)
    except InfeasibleError as exc:
        if fmt is OutputFormat.json:
            typer.echo(json.dumps({"command": "scale", "feasible": False, "message": str(exc),
                                   "joint": exc.joint, "time": exc.time,
                                   "excess": exc.excess}, indent=2))
        raise      # handle_errors: "iacli: MESSAGE" on stderr, exit 1 (InfeasibleError)
    rep = scale_document(run)
    if fmt is OutputFormat.json:
        typer.echo(json.dumps(rep, indent=2))
    else:
        typer.echo(scale_table(rep))
    if out is not None:
        with atomic_open(out / "report.json") as fh:
            json.dump(rep, fh, indent=2)
            fh.write("\n")
        frame = trajectory_frame(run.scaled)
        with atomic_open(out / "trajectory.csv") as fh:
            frame.to_csv(fh, index=False, float_format="%.17g")  # type: ignore[attr-defined]
        write_scale_markdown(out, run.model, job.trajectory, run.scaled, run.uniform, rep)
