"""``iacli calibrate``: uncertainty bounds from free-motion logs (set-membership
identification). Library entry point: :func:`calibrate`; the method is documented in
docs/calibrate.md."""

from iacli.calibration.calibrate import (
    CalibrationOptions,
    CalibrationResult,
    Quantity,
    calibrate,
)
from iacli.calibration.lp import CalibrationError

__all__ = ["CalibrationError", "CalibrationOptions", "CalibrationResult", "Quantity",
           "calibrate"]
