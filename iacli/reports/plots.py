"""PNG figures for the Markdown reports (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def torque_figure(path: Path, time_robust: FloatArray, robust: tuple[FloatArray, FloatArray],
                  time_nominal: FloatArray, nominal: tuple[FloatArray, FloatArray],
                  limits: FloatArray, joints: tuple[str, ...], unit: str) -> None:
    """Per joint: the box envelope of the robustly scaled motion and of the motion scaled
    with the nominal factor, against the limits (the paper's Fig. 7 idea).

    ``robust``/``nominal``: (lower, upper) arrays (T, n); ``limits`` (n, 2); times in s.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(joints)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 2.4 * rows), squeeze=False,
                             sharex=True)
    for k, name in enumerate(joints):
        ax = axes[k // cols][k % cols]
        ax.fill_between(time_nominal, nominal[0][:, k], nominal[1][:, k], color="tab:red",
                        alpha=0.35, lw=0, label="box envelope, nominal factor")
        ax.fill_between(time_robust, robust[0][:, k], robust[1][:, k], color="tab:blue",
                        alpha=0.45, lw=0, label="box envelope, robust factor")
        # edges as lines too: a band can be thinner than a pixel
        for t, (lo, hi), col in ((time_nominal, nominal, "tab:red"),
                                 (time_robust, robust, "tab:blue")):
            ax.plot(t, lo[:, k], color=col, lw=0.6)
            ax.plot(t, hi[:, k], color=col, lw=0.6)
        for v in limits[k]:
            ax.axhline(v, color="k", ls="--", lw=0.8)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=8)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
