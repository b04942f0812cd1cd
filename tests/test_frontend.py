"""Front-end stages (SPEC §2–§3): loops, low-pass, p-cycle memory with freeze, central difference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from _relay_signals import batch_slices
from iq_relay.core import MODE_ARMED, MODE_EXPIRED, MODE_WARMUP, MODE_WINDOW, FrontEndSettings
from iq_relay.core._frontend import (central_difference_initial_state, central_difference_step,
                                     incremental_initial_state, incremental_step, loop_quantities,
                                     lowpass_initial_state, lowpass_step)

FS = 5000.0
F = 50.0
FE = FrontEndSettings(fs_hz=FS, dv_pickup_v=0.05, di_pickup_a=0.05)
cuts = st.lists(st.integers(1, 1199), max_size=12)


def signal(n=1200, seed=0, change=True):
    """Steady 50 Hz sinusoids, then (change) from sample 700 a change of amplitude and phase."""
    t = np.arange(n) / FS
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.5, 2.0, 6)
    ph = rng.uniform(-math.pi, math.pi, 6)
    x = amp * np.cos(2 * math.pi * F * t[:, None] + ph)
    if change:
        x[700:] = 0.4 * amp * np.cos(2 * math.pi * F * t[700:, None] + ph + 1.0)
    return x


def test_loop_quantities_order():
    x = np.array([[1.0, 2.0, 4.0]])
    np.testing.assert_array_equal(loop_quantities(x), [[1.0, 2.0, 4.0, -1.0, -2.0, 3.0]])


def test_lowpass_is_3rd_order_butterworth_at_450_hz():
    # Digital Butterworth (bilinear transform): |H| = 1 / sqrt(1 + (tan(πf/fs) / tan(πfc/fs))^6).
    t = np.arange(20000) / FS
    for f_hz in (50.0, 450.0, 900.0, 1800.0):
        gain = 1 / math.sqrt(1 + (math.tan(math.pi * f_hz / FS) / math.tan(math.pi * 450.0 / FS)) ** 6)
        y, _ = lowpass_step(FE.sos, lowpass_initial_state(FE.sos, 1), np.sin(2 * math.pi * f_hz * t)[:, None])
        assert np.abs(y[10000:]).max() == pytest.approx(gain, rel=2e-3)


@settings(max_examples=25, deadline=None)
@given(cuts=cuts)
def test_stages_are_chunk_invariant(cuts):
    x = signal()
    whole_y, _ = lowpass_step(FE.sos, lowpass_initial_state(FE.sos, 6), x)
    whole_inc, _ = incremental_step(FE, incremental_initial_state(FE), whole_y)
    whole_mid, whole_d, _ = central_difference_step(central_difference_initial_state(6), whole_inc.delta, FS)
    zi, inc_state, diff_state = lowpass_initial_state(FE.sos, 6), incremental_initial_state(FE), \
        central_difference_initial_state(6)
    parts = []
    for s in batch_slices(len(x), cuts):
        y, zi = lowpass_step(FE.sos, zi, x[s])
        inc, inc_state = incremental_step(FE, inc_state, y)
        mid, d, diff_state = central_difference_step(diff_state, inc.delta, FS)
        parts.append((y, inc.delta, inc.reference, inc.mode, mid, d))
    for j, whole in enumerate((whole_y, whole_inc.delta, whole_inc.reference, whole_inc.mode, whole_mid,
                               whole_d)):
        np.testing.assert_array_equal(np.concatenate([p[j] for p in parts]), whole)


def test_steady_state_increments_vanish_and_detector_stays_quiet():
    x = signal()[:700]
    inc, _ = incremental_step(FE, incremental_initial_state(FE), x)
    assert np.abs(inc.delta[FE.memory_samples:]).max() < 1e-12
    assert (inc.mode[:FE.arm_samples] == MODE_WARMUP).all()
    assert (inc.mode[FE.arm_samples:] == MODE_ARMED).all() and inc.detection_sample == -1


@pytest.mark.parametrize("freeze", [True, False])
def test_memory_window_and_freeze(freeze):
    fe = FrontEndSettings(fs_hz=FS, dv_pickup_v=0.05, di_pickup_a=0.05, freeze_memory=freeze,
                          hold_time_s=0.07)
    x = signal(2000)
    pre = signal(2000, change=False)  # the pre-fault cycles continued
    inc, state = incremental_step(fe, incremental_initial_state(fe), x)
    k_d = inc.detection_sample
    assert 700 <= k_d <= 702
    window = np.flatnonzero(inc.mode == MODE_WINDOW)
    assert window[0] == k_d and (np.diff(window) == 1).all()
    if freeze:
        assert window[-1] + 1 == k_d + fe.hold_samples
    else:
        assert window[-1] + 1 == k_d - fe.guard_samples + fe.memory_samples
    # Inside the window the reference is the pre-fault signal, so Δx is exactly the fault change.
    np.testing.assert_allclose(inc.reference[window], pre[window], atol=1e-12)
    assert inc.mode[window[-1] + 1] == MODE_EXPIRED
    # Re-arms once a whole memory length has passed with the new steady state in memory.
    armed_again = np.flatnonzero(inc.mode[window[-1]:] == MODE_ARMED)
    assert armed_again.size and inc.mode[-1] == MODE_ARMED
    assert state.counters[0] == len(x)


def test_central_difference_is_exact_on_a_parabola_with_one_sample_delay():
    t = np.arange(50) / FS
    x = (3.0 * t**2 - t)[:, None]
    mid, d, _ = central_difference_step(central_difference_initial_state(1), x, FS)
    np.testing.assert_allclose(mid[1:, 0], x[:-1, 0])
    np.testing.assert_allclose(d[2:, 0], 6.0 * t[1:-1] - 1.0, rtol=1e-9)
