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
from iacli.errors import IacliError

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
EXIT_BAD_INPUT = 2


def fail(message: str) -> typer.Exit:
    """Print ``iacli: error: message`` on stderr and return the exit-2 exception."""
    typer.echo(f"iacli: error: {message}", err=True)
    return typer.Exit(EXIT_BAD_INPUT)


def handle_errors(func: F) -> F:
    """Map :class:`IacliError` to one line on stderr and exit code 2 (no traceback)."""

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except IacliError as exc:
            raise fail(str(exc)) from None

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


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
