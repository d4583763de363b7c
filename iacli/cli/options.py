"""Options and choices shared by the commands (typer ``Annotated`` aliases, ``str`` Enums).

An Enum option makes ``--help`` list the accepted values. Where the library (or the
command) validates a value itself with a message of its own (``--noise``, ``--outliers``,
``--params``), the option stays a ``str`` and :func:`choices` puts the Enum's values into
its metavar: ``--help`` lists them, and accepted values and messages stay as they are.
"""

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


class ReportLevel(str, Enum):
    """``detect --report`` (:data:`iacli.reports.detect_report.REPORT_LEVELS`)."""

    full = "full"
    events = "events"
    summary = "summary"


ReportOpt = Annotated[ReportLevel, typer.Option(
    "--report", help="With --out, what envelope.csv and report.mcap hold: full: every sample (see "
    "--decimate); events: only the samples within 0.5 s of an outside sample; summary: "
    "neither file is written.")]
DecimateOpt = Annotated[int, typer.Option(
    "--decimate", min=1, metavar="N", help="With --report full: keep every N-th sample "
    "outside the event windows (the windows stay at full rate).")]
EventPagesOpt = Annotated[int, typer.Option(
    "--event-pages", min=0, metavar="N", help="With --out: a zoomed page (event-NNN.png) "
    "for at most N events, those of the event windows with the largest excess relative to "
    "the width (each kept window holds up to 5000 samples in memory).")]


QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress line on stderr.")]

SchedulerOpt = Annotated[str | None, typer.Option(
    "--scheduler", metavar="ADDRESS", help="Run one task per input on Dask: a scheduler "
    "address (tcp://host:8786) or local[:N] (a LocalCluster of N worker processes); "
    "workers read the inputs (and write detect's and scale's reports), so paths must be "
    "the same on every worker. Needs iacli[dask].")]


class NoiseMode(str, Enum):
    """``calibrate --noise`` (checked by :func:`iacli.calibration.calibrate.validate_options`)."""

    declared = "declared"
    fit = "fit"


class CalibrationForm(str, Enum):
    """``calibrate --form`` (checked by the library too)."""

    auto = "auto"
    momentum = "momentum"
    per_sample = "per_sample"


class OutlierMode(str, Enum):
    """``calibrate --outliers`` (checked by the library too)."""

    exclude = "exclude"
    keep = "keep"


class TrueParamsMode(str, Enum):
    """``simulate --params`` (checked by the command)."""

    random = "random"
    vertex = "vertex"
    nominal = "nominal"


def choices(enum: type[Enum]) -> str:
    """The metavar ``<a|b|c>`` that click shows for an Enum option, for a ``str`` option."""
    return "<" + "|".join(str(m.value) for m in enum) + ">"


ConfigArg = Annotated[Path, typer.Argument(help="Configuration YAML (see docs/config.md).",
                                           metavar="CONFIG", show_default=False)]
VerboseOpt = Annotated[bool, typer.Option("--verbose", "-v", help="Log progress to stderr.")]


def set_verbosity(verbose: bool) -> None:
    """A command's own ``-v``: log progress (INFO) to stderr, as ``iacli -v`` does."""
    if verbose:
        logging.getLogger().setLevel(logging.INFO)
