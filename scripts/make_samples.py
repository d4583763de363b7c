"""Regenerate the sample trajectories in samples/ (deterministic).

    python scripts/make_samples.py

samples/lwa4p/paper_quintic.csv: the paper's scaling trajectory (sec. IV-A), a rest-to-rest
quintic from q0 = [pi/4, -pi/4, 0, -pi/4, pi/2, -pi/4] to qf = [-pi/4, pi/4, 0, pi/4, -pi/2,
-3 pi/4] rad over 5 s (the paper says t_f = 4 s once but uses and fits dt = 5 s), 1001
samples (5 ms).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from iacli.trajectory import quintic, trajectory_frame

ROOT = Path(__file__).resolve().parents[1]
LWA4P_JOINTS = tuple(f"arm_{i}_joint" for i in range(1, 7))
PAPER_Q0 = np.array([np.pi / 4, -np.pi / 4, 0.0, -np.pi / 4, np.pi / 2, -np.pi / 4])
PAPER_QF = np.array([-np.pi / 4, np.pi / 4, 0.0, np.pi / 4, -np.pi / 2, -3 * np.pi / 4])


def paper_quintic() -> str:
    traj = quintic(PAPER_Q0, PAPER_QF, 5.0, 1001, LWA4P_JOINTS)
    frame = trajectory_frame(traj)
    return str(frame.to_csv(index=False, float_format="%.17g"))  # type: ignore[attr-defined]


def main() -> None:
    out = ROOT / "samples" / "lwa4p" / "paper_quintic.csv"
    out.write_text(paper_quintic(), encoding="utf-8")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
