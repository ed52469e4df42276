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


def _sole(centre, yaw, half=(0.1, 0.06)):
    """The 4 corners (x-y) of a rectangular sole."""
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * half
    return corners @ np.array([[c, s], [-s, c]]) + centre


def test_support_margins_match_qhull_on_random_supports():
    """The vectorised margins (metrics.json's min_zmp_margin_m, the ZMP intervals) against Qhull's hull
    (conftest.qhull_margin): double supports whose soles lie side by side (collinear edges), apart, turned,
    single supports (the other sole masked), points inside and outside."""
    from conftest import qhull_margin
    from dynamimic.analysis.metrics import support_margins

    rng = np.random.default_rng(7)
    T = 400
    vertices = np.empty((T, 8, 2))
    valid = np.ones((T, 8), dtype=bool)
    for k in range(T):
        side_by_side = k % 4 == 0   # the same yaw, level: the front and back edges on one line each
        yaw = 0.0 if side_by_side else rng.uniform(-0.6, 0.6)
        vertices[k, :4] = _sole([0.0, 0.1], yaw)
        vertices[k, 4:] = _sole([0.0, -0.1] if side_by_side else rng.uniform(-0.3, 0.3, 2) + [0.0, -0.2],
                                yaw if side_by_side else rng.uniform(-0.6, 0.6))
        if k % 5 == 1:
            valid[k, rng.integers(2) * 4:][:4] = False   # single support
    points = rng.uniform(-0.4, 0.4, (T, 2))
    got = support_margins(points, vertices, valid)
    expected = np.array([qhull_margin(points[k], vertices[k][valid[k]]) for k in range(T)])
    assert (expected > 0).sum() > 40 and (expected < 0).sum() > 40   # both sides of the edge tried
    assert np.abs(got - expected).max() < 1e-12
    # fewer than two distinct vertices make no support
    assert np.isnan(support_margins(np.zeros((1, 2)), np.ones((1, 3, 2)), np.ones((1, 3), dtype=bool))).all()
