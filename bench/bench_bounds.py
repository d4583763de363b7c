"""Benchmark of the envelope engine on the 6-DoF LWA-4P sample.

    python bench/bench_bounds.py [--samples 100000] [--repeat 3]

Prints, for T samples: us/sample of ``exact`` (point qdd: configs/lwa4p_payload.yaml;
interval qdd: configs/lwa4p_detect_paper.yaml, whose acceleration error makes qdd an interval)
and of ``ianea`` (both cases); in the same run, us/sample of a Python loop over
``pinocchio.rnea`` (nominal model), and the ratios to it; then the mean and max width
ratio ianea / exact per joint. ``exact`` runs the compiled kernel (the default backend); the
numpy backend (the reference implementation) is timed next to it. Times are the best of
``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin

from iacli import load_config, torque_envelope
from iacli.dynamics.model import build_model

ROOT = Path(__file__).resolve().parents[1]


def best_of(repeat: int, fn: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def motion(model_t: int, n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.9, 2.9, (model_t, n))
    qd = rng.uniform(-1.26, 1.26, (model_t, n))
    qdd = rng.uniform(-5.0, 5.0, (model_t, n))
    return q, qd, qdd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    t = args.samples
    payload = build_model(load_config(ROOT / "configs" / "lwa4p_payload.yaml"))
    detect = build_model(load_config(ROOT / "configs" / "lwa4p_detect_paper.yaml"))
    n = payload.n
    q, qd, qdd = motion(t, n)

    pm = payload.pin_model
    pd = pm.createData()

    def rnea_loop() -> None:
        for k in range(t):
            pin.rnea(pm, pd, q[k], qd[k], qdd[k])

    base = best_of(args.repeat, rnea_loop) / t * 1e6
    print(f"samples: {t}, joints: {n}, best of {args.repeat}")
    print(f"{'baseline: pinocchio.rnea, Python loop':<52}{base:8.2f} us/sample")
    cases = [
        ("exact, point qdd (lwa4p_payload)", payload, "exact", "compiled"),
        ("  same, numpy backend", payload, "exact", "numpy"),
        ("ianea, point qdd (lwa4p_payload)", payload, "ianea", "compiled"),
        ("exact, interval qdd +-0.2 (lwa4p_detect_paper)", detect, "exact", "compiled"),
        ("  same, numpy backend", detect, "exact", "numpy"),
        ("ianea, interval qdd +-0.2 (lwa4p_detect_paper)", detect, "ianea", "compiled"),
    ]
    envs = {}
    for label, model, method, backend in cases:
        # warm-up on a small slice (imports, plan caches, loading or compiling the
        # kernel), then time the full run
        t0 = time.perf_counter()
        torque_envelope(model, q[:64], qd[:64], qdd[:64], method=method,  # type: ignore[arg-type]
                        backend=backend)
        warm = time.perf_counter() - t0
        if warm > 1.0:
            print(f"  (first call {warm:.1f} s: numba compiled the kernel; cached on disk)")
        holder: dict[str, object] = {}

        def run(model: object = model, method: str = method, backend: str = backend,
                holder: dict[str, object] = holder) -> None:
            holder["env"] = torque_envelope(model, q, qd, qdd, method=method,  # type: ignore[arg-type]
                                            backend=backend)

        dt = best_of(args.repeat, run) / t * 1e6
        if backend == "compiled":
            envs[label] = holder["env"]
        print(f"{label:<52}{dt:8.2f} us/sample   {dt / base:6.2f} x rnea loop")

    print("\nwidth ratio ianea / exact per joint: mean (over samples), median, max; samples")
    print("where the exact width is below 1e-6 of that joint's largest exact width are")
    print("left out of mean/median/max (IANEA's width there is pure over-estimation):")
    for tag in ("point qdd (lwa4p_payload)", "interval qdd +-0.2 (lwa4p_detect_paper)"):
        ex = envs[f"exact, {tag}"]
        ia = envs[f"ianea, {tag}"]
        w_ex = ex.upper - ex.lower  # type: ignore[attr-defined]
        w_ia = ia.upper - ia.lower  # type: ignore[attr-defined]
        print(f"  {tag}")
        for k, joint in enumerate(payload.config.joints):
            ok = w_ex[:, k] > 1e-6 * w_ex[:, k].max()
            r = w_ia[ok, k] / w_ex[ok, k]
            print(f"    {joint:<14} mean {r.mean():8.2f}  median {np.median(r):6.2f}  "
                  f"max {r.max():9.2f}   (mean widths: exact {w_ex[:, k].mean():7.3f}, "
                  f"ianea {w_ia[:, k].mean():7.3f} N·m; {int((~ok).sum())} left out)")


if __name__ == "__main__":
    main()
