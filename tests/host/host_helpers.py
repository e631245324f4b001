"""Helpers of the host-package tests (a uniquely named module, so that it
never collides with another directory's conftest)."""

from __future__ import annotations

import numpy as np


def dominant_frequency(t: np.ndarray, y: np.ndarray) -> float:
    """Frequency (rad/s) of the largest spectral peak of y(t), uniform t:
    Hann window, zero padding x8, Gaussian (log-parabolic) peak interpolation."""
    y = np.asarray(y, float) - np.mean(y)
    dt = float(t[1] - t[0])
    n = y.size
    nfft = 8 * int(2 ** np.ceil(np.log2(n)))
    spec = np.abs(np.fft.rfft(y * np.hanning(n), nfft))
    k = int(np.argmax(spec[1:])) + 1
    a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
    d = 0.5 * (a - c) / (a - 2 * b + c)
    return 2 * np.pi * (k + d) / (nfft * dt)
