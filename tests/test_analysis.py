"""The paper's analysis (§VI): the wavelet frequency finder, oscillation windows, the ZMP intervals."""

from __future__ import annotations

import numpy as np
import pytest

from dynamimic.analysis.wavelet import fit_amplitude, oscillation_windows, salient_scale, scalogram


@pytest.mark.parametrize("frequency", [1.3, 2.7, 4.5, 6.0])
def test_salient_frequency_of_a_sinusoid_within_5_percent(frequency):
    fs = 200.0
    t = np.arange(0, 8, 1 / fs)
    rng = np.random.default_rng(1)
    signal = 0.2 * np.sin(2 * np.pi * frequency * t + 0.4) + 0.3 * t / 8 + 0.01 * rng.normal(size=t.size)
    a, f = salient_scale(scalogram(signal, fs), 2.0, 6.0)
    assert f == pytest.approx(frequency, rel=0.05)
    assert a == pytest.approx(fs * 0.5 / f)   # the paper's relation f = fs·fw/a with fw = 0.5


def test_paper_scale_for_2_7_hz_at_200_hz():
    """The paper's a = 36 at 200 Hz for 2.7 Hz: our salient scale is within 5 % of fs·fw/f = 37."""
    fs = 200.0
    t = np.arange(0, 10, 1 / fs)
    a, _ = salient_scale(scalogram(np.sin(2 * np.pi * 2.7 * t), fs), 3.0, 7.0)
    assert a == pytest.approx(37.0, rel=0.05) and abs(a - 36) < 3


def test_oscillation_windows_find_bursts_and_their_frequencies():
    fs = 200.0
    t = np.arange(0, 12, 1 / fs)
    burst = ((t > 2) & (t < 5)) * np.sin(2 * np.pi * 2.7 * t) * 0.1 + ((t > 7) & (t < 10)) * np.sin(2 * np.pi * 4.0 * t) * 0.08
    slow = 0.3 * np.sin(2 * np.pi * 0.2 * t)   # a slow move is not an oscillation
    found = oscillation_windows(burst + slow, fs)
    assert len(found) == 2
    for o, (start, end, f, amp) in zip(found, [(2, 5, 2.7, 0.1), (7, 10, 4.0, 0.08)]):
        assert o.start == pytest.approx(start, abs=0.35) and o.end == pytest.approx(end, abs=0.35)
        assert o.frequency == pytest.approx(f, rel=0.05)
        assert o.amplitude == pytest.approx(amp, rel=0.25)   # fitted over the window, a bit wider than the burst
    assert oscillation_windows(slow, fs) == []
    assert oscillation_windows(1e-4 * np.sin(2 * np.pi * 3 * t), fs) == []   # below the amplitude floor


def test_fit_amplitude_recovers_amplitude_and_phase():
    t = np.linspace(0, 3, 600)
    amplitude, phase = fit_amplitude(t, 0.3 * np.sin(2 * np.pi * 2 * t + 1.0) + 0.5 + 0.2 * t, 2.0)
    assert amplitude == pytest.approx(0.3, rel=1e-6) and phase == pytest.approx(1.0, abs=1e-6)


def test_scalogram_refuses_nan():
    with pytest.raises(ValueError, match="finite"):
        scalogram(np.array([0.0, np.nan] * 10), 100.0)
