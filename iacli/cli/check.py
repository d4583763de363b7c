"""``iacli check``: validate a configuration and print its summary."""

from __future__ import annotations

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import ConfigArg, VerboseOpt, set_verbosity

app = typer.Typer()


@app.command()
@handle_errors
def check(config: ConfigArg, verbose: VerboseOpt = False) -> None:
    """Validate CONFIG and print a summary: joints, limits, the uncertain parameters."""
    set_verbosity(verbose)
    from iacli.cli.summary import config_summary
    from iacli.config import load_config
    from iacli.dynamics.model import build_model

    cfg = load_config(config)
    model = build_model(cfg)
    typer.echo(config_summary(model))
