"""The command line's choice Enums (iacli/cli/options.py) accept exactly what the library
accepts: the two lists are written twice (the CLI must not import numpy to show --help)."""

from __future__ import annotations

from enum import Enum
from typing import get_args

import pytest

from iacli.cli import options


@pytest.mark.parametrize(("enum", "library"), [
    (options.MethodChoice, "iacli.dynamics.envelope:Method"),
    (options.UnitChoice, "iacli.dynamics.envelope:Unit"),
    (options.TrueParamsMode, "iacli.simulation:ParamsMode"),
    (options.NoiseMode, "iacli.calibration.membership:NOISE_MODES"),
    (options.OutlierMode, "iacli.calibration.calibrate:OUTLIER_MODES"),
])
def test_cli_choices_match_the_library(enum: type[Enum], library: str) -> None:
    import importlib

    module, name = library.split(":")
    accepted = getattr(importlib.import_module(module), name)
    values = get_args(accepted) or tuple(accepted)
    assert sorted(m.value for m in enum) == sorted(values)


def test_scale_methods_are_the_use_case_methods() -> None:
    from iacli.app.scale import ScaleMethod

    assert [m.value for m in options.ScaleMethod] == list(get_args(ScaleMethod))


def test_choices_metavar() -> None:
    assert options.choices(options.NoiseMode) == "<declared|fit>"
