"""The detector on real robot logs: the UR10 free-motion logs of ../shared/data/real-logs
(skipped with a reason when absent), with the guess box of scripts/ur10_study.py.

Free motion only: no event in either log, in the momentum form (the default) and in the
paper's per-sample form; synthetic contact bumps added to the measured current are caught,
and the momentum form is narrower than the per-sample one with the same box."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "real-logs" / "ur10-ext-observer"
sys.path.insert(0, str(ROOT / "scripts"))

import ur10_study as ur  # noqa: E402

if not (DATA / "no_torque.csv").is_file():
    pytest.skip(f"the real UR10 logs are not there ({DATA}: ../shared is absent next to "
                "this clone)", allow_module_level=True)
if ur.ur10_urdf() is None:
    pytest.skip("example-robot-data (the UR10 URDF) is not installed",
                allow_module_level=True)

from iacli import load_config  # noqa: E402
from iacli.detection.detector import Detector  # noqa: E402
from iacli.dynamics.model import build_model  # noqa: E402


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Any:
    tmp = tmp_path_factory.mktemp("ur10")
    urdf = ur.ur10_urdf()
    assert urdf is not None
    return build_model(load_config(ur.write_config(tmp, urdf)))


@pytest.mark.parametrize("form", ["momentum", "per_sample"])
@pytest.mark.parametrize("name", ur.LOGS)
def test_no_event_on_free_motion(model: Any, form: str, name: str) -> None:
    res = ur.run(Detector(model, form=form), ur.read_log(DATA / name))
    assert res.form == form
    assert res.samples >= 60
    assert res.events == []


def test_momentum_narrower_than_per_sample(model: Any) -> None:
    chunk = ur.read_log(DATA / "no_torque.csv")
    mom = ur.run(Detector(model, form="momentum"), chunk)
    per = ur.run(Detector(model, form="per_sample"), chunk)
    ratio = np.array(mom.width_mean[:3]) / np.array(per.width_mean[:3])
    assert np.all(ratio < 1.0), ratio


@pytest.mark.parametrize("joint", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_bump_caught(model: Any, joint: int, sign: float) -> None:
    chunk = ur.read_log(DATA / "no_torque.csv")
    det = Detector(model)
    # no false event around the bump position without it, then a 120 N·m bump is found
    assert ur.caught(det, chunk, joint, float(chunk.t[0]) + 2.0, 0.0) is None
    delay = ur.caught(det, chunk, joint, float(chunk.t[0]) + 2.0, sign * 120.0)
    assert delay is not None and delay < 0.5


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The guess box calibrated on no_torque.csv (momentum rows, declared noise bound)."""
    from iacli.calibration import calibrate
    from iacli.config_write import dump_config
    from iacli.logs.write import write_log

    tmp = tmp_path_factory.mktemp("ur10_cal")
    urdf = ur.ur10_urdf()
    assert urdf is not None
    cfg = load_config(ur.write_config(tmp, urdf))
    log = tmp / "no_torque.csv"
    write_log(log, ur.read_log(DATA / "no_torque.csv"), cfg.joints, "csv")
    res = calibrate(cfg, [log])
    out = tmp / "cal.yaml"
    out.write_text(dump_config(res.config, out), encoding="utf-8")
    return {"res": res, "declared": build_model(cfg), "after": build_model(load_config(out))}


def test_calibration_on_real_logs(calibrated: dict[str, Any]) -> None:
    """Calibrated on one real log: no event on the other, never looser, narrower on every
    joint (measured: 0.65 / 0.74 / 0.67 / 0.46 / 0.49 / 0.51 of the declared width on
    3times.csv)."""
    res = calibrated["res"]
    assert res.form == "momentum"
    assert all(q.declared[0] <= q.calibrated[0] <= q.calibrated[1] <= q.declared[1]
               for q in res.quantities)
    assert sum(q.identified for q in res.quantities) >= 10
    for name in ur.LOGS:
        chunk = ur.read_log(DATA / name)
        before = ur.run(Detector(calibrated["declared"]), chunk)
        after = ur.run(Detector(calibrated["after"]), chunk)
        assert after.events == [], name
        ratio = np.array(after.width_mean) / np.array(before.width_mean)
        assert np.all(ratio < 0.8), (name, ratio)
