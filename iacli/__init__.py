"""iacli: guaranteed torque envelopes for robots with uncertain dynamics.

Library API (the command line is a thin layer over it)::

    from iacli import load_config, torque_envelope
    cfg = load_config("configs/lwa4p_payload.yaml")
    env = torque_envelope(cfg, q, qd, qdd, method="exact")   # q, qd, qdd: (T, n)
    env.lower, env.upper, env.nominal                        # (T, n), N·m

    from iacli import detect_logs                            # collision detection on logs
    for res in detect_logs("configs/lwa4p_detect.yaml", ["run.mcap"]):
        res.collision, res.events                            # events: t_start, joints, ...

Heavy modules (numpy, pinocchio) are imported on first use, so ``import iacli`` and
``iacli --help`` stay fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from iacli.errors import (
    ConfigError,
    IacliError,
    InputShapeError,
    InternalError,
    LogError,
    ModelError,
    TrajectoryError,
    UsageError,
)

__version__ = "0.1.0"

__all__ = [
    "Config",
    "ConfigError",
    "DetectionResult",
    "Detector",
    "Envelope",
    "IacliError",
    "InputShapeError",
    "InternalError",
    "LogError",
    "ModelError",
    "RobotModel",
    "Trajectory",
    "TrajectoryError",
    "UsageError",
    "__version__",
    "build_model",
    "detect_logs",
    "load_config",
    "open_log",
    "read_trajectory_csv",
    "simulate",
    "torque_envelope",
]

_LAZY = {
    "load_config": "iacli.config",
    "Config": "iacli.config",
    "torque_envelope": "iacli.dynamics.envelope",
    "Envelope": "iacli.dynamics.envelope",
    "build_model": "iacli.dynamics.model",
    "RobotModel": "iacli.dynamics.model",
    "read_trajectory_csv": "iacli.trajectory",
    "Trajectory": "iacli.trajectory",
    "Detector": "iacli.detection.detector",
    "DetectionResult": "iacli.detection.results",
    "detect_logs": "iacli.detection.detector",
    "open_log": "iacli.logs",
    "simulate": "iacli.simulation",
}

if TYPE_CHECKING:
    from iacli.config import Config, load_config
    from iacli.detection.detector import Detector, detect_logs
    from iacli.detection.results import DetectionResult
    from iacli.dynamics.envelope import Envelope, torque_envelope
    from iacli.dynamics.model import RobotModel, build_model
    from iacli.logs import open_log
    from iacli.simulation import simulate
    from iacli.trajectory import Trajectory, read_trajectory_csv


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'iacli' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(mod), name)
