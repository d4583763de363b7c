"""Filtering of bounds (notes sec. 4): iacli's h+/h- filtering keeps containment for any
linear filter; naive filtering of the bounds breaks it with an overshooting filter."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from iacli.config import FilterSpec
from iacli.detection.events import EventBuilder
from iacli.detection.filters import BoundFilter, impulse_response

FS = 500.0
SPECS = {
    "lowpass1": FilterSpec("lowpass", 1, 5.0, None),
    "lowpass3": FilterSpec("lowpass", 3, 20.0, None),
    "butterworth2": FilterSpec("butterworth", 2, 5.0, None),
    "butterworth4": FilterSpec("butterworth", 4, 30.0, None),
    "moving_average": FilterSpec("moving_average", 0, None, 0.02),
    "none": FilterSpec("none", 0, None, None),
}


def _adversarial(t_len: int, n: int, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Narrow, slowly moving bounds; the signal jumps between them (steps excite the
    overshoot of a Butterworth), sometimes random inside."""
    t = np.arange(t_len) / FS
    mid = 10.0 * np.sin(2 * np.pi * 0.3 * t)[:, None] * np.ones((1, n))
    rad = 0.5 + 0.2 * np.sin(2 * np.pi * 2.0 * t)[:, None] * np.ones((1, n))
    lo, hi = mid - rad, mid + rad
    phase = (np.arange(t_len) // 150) % 2 == 0
    x = np.where(phase[:, None], hi, lo)
    noisy = rng.random((t_len, n)) < 0.2
    x = np.where(noisy, lo + rng.random((t_len, n)) * (hi - lo), x)
    return x, lo, hi


def _filter_blocks(h: np.ndarray, x: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = BoundFilter(h, x.shape[1])
    parts = [f.push(x[s:s + block], lo[s:s + block], hi[s:s + block])
             for s in range(0, len(x), block)]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]


def _naive(h: np.ndarray, a: np.ndarray) -> np.ndarray:
    k = len(h)
    pad = np.concatenate([np.repeat(a[:1], k - 1, axis=0), a])
    return np.stack([np.convolve(pad[:, j], h)[k - 1:k - 1 + len(a)] for j in range(a.shape[1])],
                    axis=1)


@pytest.mark.parametrize("name", list(SPECS))
def test_sound_filtering_contains_filtered_signal(name: str) -> None:
    rng = np.random.default_rng(1)
    x, lo, hi = _adversarial(12_000, 3, rng)
    h = impulse_response(SPECS[name], FS)
    xs, lf, hf = _filter_blocks(h, x, lo, hi, block=2777)   # odd blocks: state carry-over
    assert int(np.sum((xs < lf) | (xs > hf))) == 0
    # the filtered signal is the filter applied to the signal (history = first sample)
    assert np.allclose(xs, _naive(h, x), atol=1e-9)
    # non-negative responses lose nothing: the sound bounds are the naive ones
    if np.all(h >= 0):
        assert np.allclose(lf, _naive(h, lo), atol=1e-7)
        assert np.allclose(hf, _naive(h, hi), atol=1e-7)


@pytest.mark.parametrize("name", ["butterworth2", "butterworth4"])
def test_naive_filtering_breaks_with_overshoot(name: str) -> None:
    """The paper's rule (filter lower and upper like the signal) misses samples with a
    second-order Butterworth; iacli's split keeps every one."""
    rng = np.random.default_rng(2)
    x, lo, hi = _adversarial(12_000, 3, rng)
    h = impulse_response(SPECS[name], FS)
    assert np.any(h < 0)
    naive_miss = int(np.sum((_naive(h, x) < _naive(h, lo)) | (_naive(h, x) > _naive(h, hi))))
    xs, lf, hf = _filter_blocks(h, x, lo, hi, block=4096)
    assert naive_miss > 100
    assert int(np.sum((xs < lf) | (xs > hf))) == 0


def test_initial_state_from_first_sample() -> None:
    """A constant signal inside constant bounds stays inside from sample 0 (a zero initial
    state would start the filtered signal at 0, outside)."""
    h = impulse_response(SPECS["butterworth2"], FS)
    x = np.full((50, 1), 7.0)
    xs, lf, hf = _filter_blocks(h, x, x - 0.1, x + 0.1, block=50)
    assert np.allclose(xs, 7.0) and np.all((lf <= xs) & (xs <= hf))


def test_restart_after_reset() -> None:
    h = impulse_response(SPECS["lowpass1"], FS)
    f = BoundFilter(h, 1)
    f.push(np.zeros((10, 1)), -np.ones((10, 1)), np.ones((10, 1)))
    f.reset()
    xs, _, _ = f.push(np.full((5, 1), 3.0), np.full((5, 1), 2.0), np.full((5, 1), 4.0))
    assert np.allclose(xs, 3.0)


def test_fft_rounding_margin_against_exact_convolution() -> None:
    """Exact rational convolution of a few outputs: the float results lie within the
    margin the filter adds (and far inside it)."""
    rng = np.random.default_rng(5)
    h = impulse_response(SPECS["butterworth2"], FS)[:200]
    x, lo, hi = _adversarial(3000, 1, rng)
    x = x * 1e3
    lo, hi = lo * 1e3 - 1e-6, hi * 1e3 + 1e-6
    xs, lf, hf = _filter_blocks(h, x, lo, hi, block=3000)
    hf_ = [Fraction(float(v)) for v in h]
    k = len(h)
    pad = np.concatenate([np.repeat(x[:1], k - 1, axis=0), x])[:, 0]
    worst = 0.0
    for t in rng.integers(0, 3000, 25):
        exact = sum(hf_[i] * Fraction(float(pad[t + k - 1 - i])) for i in range(k))
        worst = max(worst, abs(float(exact - Fraction(float(xs[t, 0])))))
        assert lf[t, 0] <= float(exact) <= hf[t, 0]
    margin = 1e-9 * float(np.abs(h).sum()) * float(np.abs(hi).max())
    assert worst < 1e-3 * margin


def test_events_merge_across_joints_and_short_gaps() -> None:
    t = np.arange(1000) * 0.002
    idx = np.arange(1000)
    lo = -np.ones((1000, 2))
    hi = np.ones((1000, 2))
    x = np.zeros((1000, 2))
    x[100:110, 0] = 1.5       # joint a, 0.200-0.218 s
    x[115:120, 1] = -2.0      # joint b, 10 ms later: merged (gap 0.05 s)
    x[600:601, 0] = 3.0       # far later: a second event
    b = EventBuilder(("a", "b"), merge_gap=0.05)
    # feed in two blocks split inside the first event
    b.push(t[:105], idx[:105], x[:105], lo[:105], hi[:105], np.zeros((105, 2)))
    b.push(t[105:], idx[105:], x[105:], lo[105:], hi[105:], np.zeros((895, 2)))
    ev = b.finish()
    assert len(ev) == 2
    assert ev[0].joints == ("a", "b")
    assert ev[0].first == 100 and ev[0].last == 119
    assert ev[0].peaks["b"].excess == pytest.approx(1.0)
    assert ev[0].peaks["b"].side == "below"
    assert ev[0].peaks["a"].relative == pytest.approx(0.25)
    assert ev[1].peaks["a"].excess == pytest.approx(2.0)
    assert ev[0].samples_outside == 15
