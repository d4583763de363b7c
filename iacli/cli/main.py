"""Entry point of the ``iacli`` command. Heavy imports live inside the commands."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from enum import Enum
from functools import wraps
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from iacli import __version__
from iacli.errors import EXIT_BAD_INPUT, EXIT_FOUND, IacliError, InternalError

app = typer.Typer(
    name="iacli",
    help="Guaranteed torque envelopes for robots with uncertain dynamics "
    "(URDF + parameter intervals).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

F = TypeVar("F", bound=Callable[..., Any])


def handle_errors(func: F) -> F:
    """The one place where an exception becomes an exit code (its class's ``exit_code``,
    :mod:`iacli.errors`): an :class:`IacliError` one line on stderr (``iacli: error: ...``;
    a finding such as "infeasible" without ``error:``), an OS error (unwritable output, ...)
    one line and exit 2, any other exception (an :class:`InternalError` or an unexpected
    one) one line and exit 3 (never 1, which means "infeasible" or "collision"; ``-v``
    shows its traceback)."""

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except IacliError as exc:
            label = "" if exc.exit_code == EXIT_FOUND else "error: "
            typer.echo(f"iacli: {label}{exc}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            typer.echo(f"iacli: error: {where}{exc.strerror or exc}", err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except Exception as exc:
            if logging.getLogger().isEnabledFor(logging.INFO):
                logging.getLogger("iacli").exception("internal error")
            typer.echo(f"iacli: internal error: {type(exc).__name__}: {exc} (a bug: please "
                       "report it; -v shows the traceback)", err=True)
            raise typer.Exit(InternalError.exit_code) from None

    return wrapper  # type: ignore[return-value]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"iacli {__version__}")
        raise typer.Exit(0)


@app.callback()
def main_callback(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v",
                                          help="Log progress to stderr.")] = False,
) -> None:
    """Guaranteed torque envelopes for robots with uncertain dynamics."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="iacli: %(levelname)s: %(message)s", stream=sys.stderr)


class MethodChoice(str, Enum):
    exact = "exact"
    ianea = "ianea"


class UnitChoice(str, Enum):
    torque = "torque"
    current = "current"


ConfigArg = Annotated[Path, typer.Argument(help="Configuration YAML (see docs/config.md).",
                                           metavar="CONFIG", show_default=False)]
VerboseOpt = Annotated[bool, typer.Option("--verbose", "-v", help="Log progress to stderr.")]


def _log_level(verbose: bool) -> None:
    if verbose:
        logging.getLogger().setLevel(logging.INFO)


@app.command()
@handle_errors
def check(config: ConfigArg, verbose: VerboseOpt = False) -> None:
    """Validate CONFIG and print a summary: joints, limits, the uncertain parameters."""
    _log_level(verbose)
    from iacli.cli.summary import config_summary
    from iacli.config import load_config
    from iacli.dynamics.model import build_model

    cfg = load_config(config)
    model = build_model(cfg)
    typer.echo(config_summary(model))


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
    _log_level(verbose)
    from iacli.config import load_config
    from iacli.dynamics.envelope import torque_envelope
    from iacli.dynamics.model import build_model
    from iacli.reports.atomic import atomic_open
    from iacli.reports.bounds_csv import write_bounds_csv
    from iacli.trajectory import read_trajectory_csv

    cfg = load_config(config)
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


class ScaleMethod(str, Enum):
    EXACT = "exact"
    SPLIT = "split"
    TOPP = "topp"


class OutputFormat(str, Enum):
    table = "table"
    json = "json"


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
    _log_level(verbose)
    import json

    from iacli.config import load_config
    from iacli.dynamics.model import build_model
    from iacli.errors import ConfigError, UsageError
    from iacli.reports.atomic import atomic_open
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


# commands in their own modules register themselves on ``app``
from iacli.cli import calibrate_cmd, detect_cmd  # noqa: E402, F401


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    # run the imported module's app (the one the command modules registered on)
    from iacli.cli.main import main as _main

    _main()
