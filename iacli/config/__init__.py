"""Configuration YAML -> frozen dataclasses, validated with key paths.

:mod:`iacli.config.schema` holds the dataclasses, :mod:`iacli.config.parse` the parser
(:func:`load_config`, :func:`parse_config`); every key is documented with its unit in
``docs/config.md``.
"""

from iacli.config.parse import TOP_KEYS, load_config, parse_config
from iacli.config.schema import (
    INERTIA_KEYS,
    Config,
    DetectionSpec,
    FilterSpec,
    Interval,
    JointTerms,
    Limits,
    LinkUncertainty,
    Payload,
    RobotConfig,
    TrajectorySpec,
)

__all__ = ["INERTIA_KEYS", "TOP_KEYS", "Config", "DetectionSpec", "FilterSpec", "Interval",
           "JointTerms", "Limits", "LinkUncertainty", "Payload", "RobotConfig",
           "TrajectorySpec", "load_config", "parse_config"]
