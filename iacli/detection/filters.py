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

Convolution runs by FFT in blocks; its rounding error is covered by a margin of
``FFT_MARGIN * sum|h| * max|input|`` over the block (``FFT_MARGIN`` = 1e-9, over 1e3 times
the Higham-style bound ``c log2(N) u sqrt(N) ||h||_1 max|x|`` for the block sizes used,
and checked in the tests against exact rational convolution).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.config import FilterSpec
from iacli.errors import IacliError

FloatArray = NDArray[np.float64]
TAIL = 1e-12
FFT_MARGIN = 1e-9
MAX_TAPS = 1 << 16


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
    if fc >= 0.5 * fs:
        raise IacliError(f"detection.filter.cutoff_hz: {fc:g} Hz is not below the Nyquist "
                         f"frequency of the log ({0.5 * fs:g} Hz)")
    if spec.kind == "lowpass":
        a = math.exp(-2.0 * math.pi * fc / fs)
        b_coef, a_coef = np.array([1.0 - a]), np.array([1.0, -a])
        for _ in range(spec.order - 1):
            b_coef = np.convolve(b_coef, [1.0 - a])
            a_coef = np.convolve(a_coef, [1.0, -a])
    elif spec.kind == "butterworth":
        from scipy.signal import butter

        b_coef, a_coef = butter(spec.order, fc, btype="low", fs=fs)
    else:  # pragma: no cover - validated in config
        raise IacliError(f"detection.filter.type: unknown {spec.kind!r}")
    return _truncated_iir(np.asarray(b_coef, float), np.asarray(a_coef, float), fs / fc)


def _truncated_iir(b: FloatArray, a: FloatArray, period: float) -> FloatArray:
    from scipy.signal import lfilter

    n = int(min(MAX_TAPS, max(64, 60 * period * len(a))))
    imp = np.zeros(n)
    imp[0] = 1.0
    h = np.asarray(lfilter(b, a, imp), float)
    mass = np.abs(h)
    tail = np.cumsum(mass[::-1])[::-1]          # tail[k] = sum_{i >= k} |h_i|
    keep = int(np.argmax(tail < TAIL * tail[0])) if np.any(tail < TAIL * tail[0]) else n
    return h[:max(1, keep)]


@dataclass
class _State:
    hist: FloatArray    # (K-1, c) last inputs


class BoundFilter:
    """Stateful causal filter of ``(signal, lower, upper)`` blocks, (T, n) each.

    ``push`` returns the filtered signal and sound filtered bounds for the block; call
    ``reset()`` where the stream is interrupted (the next sample restarts the state).
    """

    def __init__(self, h: FloatArray, n: int, block: int = 8192) -> None:
        self.h = np.asarray(h, float)
        self.habs = np.abs(self.h)
        self.k = self.h.shape[0]
        self.n = n
        self.nonneg = bool(np.all(self.h >= 0))
        self.l1 = float(self.habs.sum())
        self._state: _State | None = None
        self._fft: dict[int, tuple[NDArray[np.complex128], NDArray[np.complex128]]] = {}
        self.block = block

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
        out = np.empty((t, 3 * self.n))
        step = self.block
        for s in range(0, t, step):
            e = min(t, s + step)
            seg = full[s:e + self.k - 1]
            nfft = 1 << math.ceil(math.log2(seg.shape[0]))  # no wrap-around
            hs, hsa = self._spectra(nfft)
            spec = np.fft.rfft(seg, nfft, axis=0)
            y_sig_mid = np.fft.irfft(spec[:, :2 * self.n] * hs[:, None], nfft, axis=0)
            y_rad = np.fft.irfft(spec[:, 2 * self.n:] * hsa[:, None], nfft, axis=0)
            lo_i, hi_i = self.k - 1, self.k - 1 + (e - s)
            out[s:e, :2 * self.n] = y_sig_mid[lo_i:hi_i]
            out[s:e, 2 * self.n:] = y_rad[lo_i:hi_i]
        xs = out[:, :self.n]
        ms = out[:, self.n:2 * self.n]
        rs = out[:, 2 * self.n:]
        scale = FFT_MARGIN * self.l1 * float(np.max(np.abs(full))) if full.size else 0.0
        lo_f = ms - rs - scale
        hi_f = ms + rs + scale
        return xs, lo_f, hi_f
