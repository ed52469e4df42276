"""The paper's frequency analysis (§VI-A): a scalogram with the Gaussian-derivative wavelet of order 4,
the salient scale a of a window and its frequency f = fs·fw/a (fw = 0.5 for 'gaus4').

PyWavelets normalises the coefficients by 1/√a, which puts the ridge of a pure sinusoid at a scale
5 % below fs·fw/f (the paper's a = 36 for 2.7 Hz is that ridge: 200·0.5/36 = 2.78 Hz). The salient scale
here is the ridge of |W(a, t)|·√a, where a sinusoid of frequency f peaks at a = fs·fw/f to within 2 %.

Oscillation windows are found, not given. |W(a, t)|/√a is proportional to the amplitude of an oscillation
whatever its scale, so its largest value over the scales of `band` (the ridge) says how strongly the
joint oscillates at t. A time belongs to a window where the ridge exceeds `threshold` times its largest
value over the clip, and a window must last at least two periods of its frequency; a window whose
salient scale sits at the edge of the band is dropped (its true frequency lies outside). The first and last
half period of the lowest band frequency are left out (the wavelet sees past the clip's ends there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pywt
from scipy.ndimage import maximum_filter1d

WAVELET = "gaus4"
CENTER_FREQUENCY = pywt.central_frequency(WAVELET)   # 0.5
BAND_HZ = (0.8, 8.0)   # below, a dance's slow moves (weight shifts, turns) are not oscillations


@dataclass(frozen=True)
class Scalogram:
    t: np.ndarray
    scales: np.ndarray          # in samples
    frequencies: np.ndarray     # Hz, fs·fw/a
    power: np.ndarray           # (scales, T): |W(a, t)|·√a, whose ridge over a gives the frequency
    fs: float

    @property
    def amplitude(self) -> np.ndarray:
        """|W(a, t)|/√a, proportional to an oscillation's amplitude at any scale, taken as its largest
        value over one period of each scale (the real wavelet's |W| dips twice per period)."""
        raw = self.power / self.scales[:, None]
        return np.array([maximum_filter1d(row, max(1, int(round(a / CENTER_FREQUENCY))), mode="nearest")
                         for row, a in zip(raw, self.scales)])


@dataclass(frozen=True)
class Oscillation:
    start: float
    end: float
    scale: float                # salient scale a (samples)
    frequency: float            # fs·fw/a, Hz
    amplitude: float            # of the best-fitting sinusoid at that frequency in the window


def scalogram(signal: np.ndarray, fs: float, band_hz=BAND_HZ, n_scales: int = 160) -> Scalogram:
    signal = np.asarray(signal, dtype=float)
    if signal.ndim != 1 or len(signal) < 8 or not np.all(np.isfinite(signal)):
        raise ValueError("scalogram: expected a finite 1-D signal of at least 8 samples")
    f_lo, f_hi = band_hz
    scales = np.geomspace(fs * CENTER_FREQUENCY / f_hi, fs * CENTER_FREQUENCY / f_lo, n_scales)
    coefs, _ = pywt.cwt(signal - signal.mean(), scales, WAVELET, sampling_period=1.0 / fs, method="fft")
    return Scalogram(np.arange(len(signal)) / fs, scales, fs * CENTER_FREQUENCY / scales,
                     np.abs(coefs) * np.sqrt(scales)[:, None], fs)


def salient_scale(s: Scalogram, start: float, end: float) -> tuple[float, float]:
    """(a, f) of the scale with the largest mean power over [start, end]."""
    cols = (s.t >= start) & (s.t <= end)
    if not cols.any():
        raise ValueError(f"window [{start}, {end}] s holds no sample")
    i = int(np.argmax(s.power[:, cols].mean(axis=1)))
    return float(s.scales[i]), float(s.frequencies[i])


def fit_amplitude(t: np.ndarray, signal: np.ndarray, frequency: float) -> tuple[float, float]:
    """(amplitude, phase) of the sinusoid A sin(2πf t + φ) + c + d t closest to the signal (least squares)."""
    w = 2 * np.pi * frequency * t
    basis = np.column_stack([np.sin(w), np.cos(w), np.ones_like(t), t - t.mean()])
    (s, c, *_), *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return float(np.hypot(s, c)), float(np.arctan2(c, s))


def oscillation_windows(signal: np.ndarray, fs: float, threshold: float = 0.4, band_hz=BAND_HZ,
                        min_amplitude: float = 0.005) -> list[Oscillation]:
    """The windows where the signal oscillates (see the module's docstring); oscillations whose fitted
    amplitude is below `min_amplitude` (signal units: 0.005 rad is 0.3°) are not reported."""
    s = scalogram(signal, fs, band_hz)
    amplitude = s.amplitude
    ridge = amplitude.max(axis=0)
    ridge_f = s.frequencies[np.argmax(amplitude, axis=0)]
    edge = 0.5 / band_hz[0]
    inside = (s.t >= s.t[0] + edge) & (s.t <= s.t[-1] - edge)
    peak = ridge[inside].max() if inside.any() else 0.0
    if peak <= 0:
        return []
    on = inside & (ridge >= threshold * peak)
    windows = []
    for start, end in _runs(on):
        t0, t1 = s.t[start], s.t[end - 1]
        if t1 - t0 < 2.0 / np.median(ridge_f[start:end]):
            continue
        a, f = salient_scale(s, t0, t1)
        if not band_hz[0] * 1.03 < f < band_hz[1] / 1.03:
            continue   # the ridge at the band's edge: the oscillation's frequency lies outside the band
        cols = slice(start, end)
        amplitude, _ = fit_amplitude(s.t[cols], np.asarray(signal, float)[cols], f)
        if amplitude >= min_amplitude:
            windows.append(Oscillation(float(t0), float(t1), a, f, amplitude))
    return windows


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the runs of True."""
    edges = np.diff(np.r_[0, mask.astype(int), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))
