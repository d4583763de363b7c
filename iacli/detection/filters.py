"""Causal linear filters for a signal and, soundly, for its bounds (paper Fig. 4-6).

Every filter is applied as its impulse response ``h`` (K taps, FIR; an IIR response is
truncated where the remaining mass is below 1e-12 of ``sum |h|``; that truncated FIR *is*
the filter, applied identically to the signal and the bounds). For samples with
``lower <= x <= upper``, writing ``m = (lower + upper) / 2`` and ``r = (upper - lower) / 2``:

    |h * x - h * m| = |h * (x - m)| <= |h| * r

so ``[h * m - |h| * r, h * m + |h| * r]`` contains ``h * x`` for *any* linear filter; it
equals ``[h+ * lower - h- * upper, h+ * upper - h- * lower]`` (notes sec. 4). A filter whose
response is never negative (first-order low-pass and its cascades, moving average) gets
exactly ``[h * lower, h * upper]``; a Butterworth of order >= 2 overshoots and its naive
``[h * lower, h * upper]`` would not contain ``h * x``.

The state starts (and restarts after an interruption of the stream) as if the first
sample's values had been held forever: history padded with them (the signal, ``m`` and
``r`` alike, so containment holds from the first sample on).

Convolution runs by FFT in blocks (``max(2048, 4 K)`` outputs each); its rounding error is
covered per block and joint by a margin of ``FFT_MARGIN * sum|h| * max|input|`` over that
block's inputs (``FFT_MARGIN`` = 1e-9: about 100 times a Higham-style bound
``c log2(N) u sqrt(N) ||h||_1 max|x|`` at the largest FFT size, and ~1e6 times the error
measured against exact rational convolution in the tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.config import FilterSpec
from iacli.errors import ConfigError, IacliError

FloatArray = NDArray[np.float64]
TAIL = 1e-12
FFT_MARGIN = 1e-9
MAX_TAPS = 1 << 16


def check_cutoff(fc: float, fs: float) -> None:
    """Raise :class:`~iacli.errors.ConfigError` (exit 2) unless the cutoff ``fc`` (Hz) is
    below the Nyquist frequency of a log sampled at ``fs`` (Hz); an absurdly slow rate is
    named as what it usually is, a time column in ns or us."""
    if fc < 0.5 * fs:
        return
    hint = (f"; one sample every {1.0 / fs:.3g} s: is the log's time in ns or us? iacli "
            "reads seconds" if fs < 0.01 else "")
    raise ConfigError(f"detection.filter.cutoff_hz: {fc:g} Hz is not below the Nyquist "
                      f"frequency of the log ({0.5 * fs:g} Hz{hint})")


def impulse_response(spec: FilterSpec, fs: float) -> FloatArray:
    """Impulse response (K,) of the filter at sample rate ``fs`` (Hz), truncated (module
    docstring). ``none`` gives ``[1.0]``."""
    if spec.kind == "none":
        return np.ones(1)
    if spec.kind == "moving_average":
        assert spec.window_s is not None
        w = max(1, round(spec.window_s * fs))
        return np.full(w, 1.0 / w)
    assert spec.cutoff_hz is not None
    fc = spec.cutoff_hz
    check_cutoff(fc, fs)
    n = int(min(MAX_TAPS, max(64, 60 * (fs / fc) * spec.order)))
    if spec.kind == "lowpass":
        # cascade of first-order sections: convolve their (stable, closed-form) responses
        a = math.exp(-2.0 * math.pi * fc / fs)
        first = np.asarray((1.0 - a) * a ** np.arange(n), dtype=np.float64)
        h = first
        for _ in range(spec.order - 1):
            h = np.asarray(np.convolve(h, first)[:n], dtype=np.float64)
    elif spec.kind == "butterworth":
        from scipy.signal import butter, sosfilt

        sos = butter(spec.order, fc, btype="low", fs=fs, output="sos")
        imp = np.zeros(n)
        imp[0] = 1.0
        h = np.asarray(sosfilt(sos, imp), float)
    else:  # pragma: no cover - validated in config
        raise IacliError(f"detection.filter.type: unknown {spec.kind!r}")
    return _truncate(h, spec, fs)


def _truncate(h: FloatArray, spec: FilterSpec, fs: float) -> FloatArray:
    """Cut ``h`` where the remaining mass is below :data:`TAIL` of ``sum |h|``; refuse a
    response that is not finite, has not decayed within :data:`MAX_TAPS`, or whose DC gain
    is not 1 (a badly conditioned design)."""
    what = (f"detection.filter: {spec.kind} order {spec.order} at {spec.cutoff_hz:g} Hz "
            f"(sampling {fs:g} Hz)")
    if not np.all(np.isfinite(h)):
        raise IacliError(f"{what}: the filter's impulse response is not finite")
    mass = np.abs(h)
    tail = np.cumsum(mass[::-1])[::-1]          # tail[k] = sum_{i >= k} |h_i|
    small = tail < TAIL * tail[0]
    if not np.any(small):
        raise IacliError(f"{what}: the impulse response does not decay within {len(h)} "
                         "samples; raise cutoff_hz or lower the order")
    h = h[:max(1, int(np.argmax(small)))]
    if abs(float(h.sum()) - 1.0) > 1e-6:
        raise IacliError(f"{what}: DC gain {float(h.sum()):.6g} instead of 1 (numerically "
                         "ill-conditioned); raise cutoff_hz or lower the order")
    return h


@dataclass
class _State:
    hist: FloatArray    # (K-1, c) last inputs


class BoundFilter:
    """Stateful causal filter of ``(signal, lower, upper)`` blocks, (T, n) each.

    ``push`` returns the filtered signal and sound filtered bounds for the block; call
    ``reset()`` where the stream is interrupted (the next sample restarts the state).
    """

    def __init__(self, h: FloatArray, n: int, block: int | None = None) -> None:
        self.h = np.asarray(h, float)
        self.habs = np.abs(self.h)
        self.k = self.h.shape[0]
        self.n = n
        self.nonneg = bool(np.all(self.h >= 0))
        self.l1 = float(self.habs.sum())
        self._state: _State | None = None
        self._fft: dict[int, tuple[NDArray[np.complex128], NDArray[np.complex128]]] = {}
        self.block = block if block is not None else max(2048, 4 * self.k)

    @property
    def delay_samples(self) -> float:
        """Group delay at DC (samples): ``sum k h_k / sum h_k``."""
        s = float(self.h.sum())
        return float(np.arange(self.k) @ self.h / s) if s else 0.0

    def reset(self) -> None:
        self._state = None

    def _spectra(self, nfft: int) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        got = self._fft.get(nfft)
        if got is None:
            got = self._fft[nfft] = (np.fft.rfft(self.h, nfft), np.fft.rfft(self.habs, nfft))
        return got

    def push(self, x: FloatArray, lower: FloatArray, upper: FloatArray
             ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Filter one block; arrays (T, n). Returns (signal, lower, upper) filtered."""
        t = x.shape[0]
        if t == 0:
            return x.copy(), lower.copy(), upper.copy()
        mid = 0.5 * (lower + upper)
        # an upper bound of the distance from the (rounded) mid to either bound
        rad = np.nextafter(np.maximum(upper - mid, mid - lower), np.inf)
        cur = np.concatenate([x, mid, rad], axis=1)          # (T, 3n)
        if self.k == 1:
            g = self.h[0]
            xs, ms, rs = g * x, g * mid, abs(g) * rad
            lo_f, hi_f = ms - rs, ms + rs
            self._state = _State(np.zeros((0, 3 * self.n)))
            return xs, np.nextafter(lo_f, -np.inf), np.nextafter(hi_f, np.inf)
        if self._state is None:
            self._state = _State(np.repeat(cur[:1], self.k - 1, axis=0))
        full = np.concatenate([self._state.hist, cur], axis=0)   # (K-1+T, 3n)
        self._state = _State(full[-(self.k - 1):].copy())
        n = self.n
        xs = np.empty((t, n))
        lo_f = np.empty((t, n))
        hi_f = np.empty((t, n))
        step = self.block
        for s in range(0, t, step):
            e = min(t, s + step)
            seg = full[s:e + self.k - 1]
            nfft = 1 << math.ceil(math.log2(seg.shape[0]))  # no wrap-around
            hs, hsa = self._spectra(nfft)
            spec = np.fft.rfft(seg, nfft, axis=0)
            y_sig_mid = np.fft.irfft(spec[:, :2 * n] * hs[:, None], nfft, axis=0)
            y_rad = np.fft.irfft(spec[:, 2 * n:] * hsa[:, None], nfft, axis=0)
            lo_i, hi_i = self.k - 1, self.k - 1 + (e - s)
            ms = y_sig_mid[lo_i:hi_i, n:]
            rs = y_rad[lo_i:hi_i]
            # rounding margin per joint from this block's own inputs (a glitch elsewhere
            # does not widen it)
            mag = np.abs(seg).max(axis=0)
            scale = FFT_MARGIN * self.l1 * np.maximum(np.maximum(mag[:n], mag[n:2 * n]),
                                                      mag[2 * n:])
            xs[s:e] = y_sig_mid[lo_i:hi_i, :n]
            lo_f[s:e] = ms - rs - scale
            hi_f[s:e] = ms + rs + scale
        return xs, lo_f, hi_f


def fir_segments(h: FloatArray, x: FloatArray, segments: list[tuple[int, int]]) -> FloatArray:
    """Causal FIR ``y[t] = sum_k h[k] x[t - k]`` of ``x`` (T, c) along time, restarted on
    each ``[start, stop)`` of ``segments`` with the detector's initial state (the
    segment's first sample held before it). Rows outside every segment are 0.

    Plain floating point (FFT overlap-add): for linear functions of the data, e.g. the
    regressor columns of ``iacli calibrate``; the detector's sound bounds use
    :class:`BoundFilter`.
    """
    from scipy.signal import oaconvolve

    h = np.asarray(h, float)
    k = h.shape[0]
    out = np.zeros(x.shape)
    for a, b in segments:
        if b <= a:
            continue
        seg = x[a:b]
        if k > 1:
            seg = np.concatenate([np.repeat(seg[:1], k - 1, axis=0), seg], axis=0)
        hh = h.reshape((k,) + (1,) * (x.ndim - 1))
        y = oaconvolve(seg, hh, axes=0) if k > 1 else seg * h[0]
        out[a:b] = y[k - 1:k - 1 + (b - a)]
    return out


def settle_samples(h: FloatArray, fraction: float = 1e-3) -> int:
    """Samples after which the tail of ``|h|`` holds less than ``fraction`` of its l1 norm
    (how long an input spike keeps influencing the filtered signal)."""
    a = np.abs(np.asarray(h, float))
    tot = float(a.sum())
    if tot == 0:
        return 0
    tail = np.cumsum(a[::-1])[::-1]          # tail[k] = sum_{i >= k} |h_i|
    big = np.flatnonzero(tail > fraction * tot)
    return int(big[-1]) + 1 if big.size else 0
