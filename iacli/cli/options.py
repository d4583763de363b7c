"""Options and choices shared by the commands (typer ``Annotated`` aliases, ``str`` Enums:
``--help`` lists an Enum option's accepted values)."""

from __future__ import annotations

import logging
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer


class MethodChoice(str, Enum):
    """Envelope method (:func:`iacli.dynamics.envelope.torque_envelope`'s ``method``)."""

    exact = "exact"
    ianea = "ianea"


class UnitChoice(str, Enum):
    """Output unit of ``bounds``."""

    torque = "torque"
    current = "current"


class ScaleMethod(str, Enum):
    """``scale --method``."""

    EXACT = "exact"
    SPLIT = "split"
    TOPP = "topp"


class OutputFormat(str, Enum):
    """stdout format of ``scale``, ``detect`` and ``calibrate``."""

    table = "table"
    json = "json"


ConfigArg = Annotated[Path, typer.Argument(help="Configuration YAML (see docs/config.md).",
                                           metavar="CONFIG", show_default=False)]
VerboseOpt = Annotated[bool, typer.Option("--verbose", "-v", help="Log progress to stderr.")]


def set_verbosity(verbose: bool) -> None:
    """A command's own ``-v``: log progress (INFO) to stderr, as ``iacli -v`` does."""
    if verbose:
        logging.getLogger().setLevel(logging.INFO)
