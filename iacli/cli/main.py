"""Entry point of the ``iacli`` command: the root Typer app, its global options, and the
commands, one module each (each its own ``typer.Typer``, merged here in this order).

Imports only go down: command modules import :mod:`iacli.cli.options` and
:mod:`iacli.cli.exits`, never this module. Heavy imports live inside the commands.
"""

from __future__ import annotations

import logging
import sys
from typing import Annotated

import typer

from iacli import __version__
from iacli.cli import bounds, calibrate, check, detect, scale, simulate

app = typer.Typer(
    name="iacli",
    help="Guaranteed torque envelopes for robots with uncertain dynamics "
    "(URDF + parameter intervals).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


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


for _command in (check, bounds, scale, calibrate, detect, simulate):
    app.add_typer(_command.app)


def main() -> None:
    """Console-script entry point. A usage error (missing argument, unknown option, bad
    choice) is one line ``iacli: error: ...`` and exit 2, like every other bad input
    (click's default is three lines); Ctrl-C exits 130 (never 1, which means "found")."""
    try:
        rc = app(standalone_mode=False)
    except typer.Abort:
        typer.echo("iacli: interrupted", err=True)
        sys.exit(130)
    except typer.TyperException as exc:        # click's usage errors (typer vendors click)
        fmt = getattr(exc, "format_message", None)
        ctx = getattr(exc, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        typer.echo(f"iacli: error: {fmt() if fmt else exc}{hint}", err=True)
        sys.exit(2)
    sys.exit(rc if isinstance(rc, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
