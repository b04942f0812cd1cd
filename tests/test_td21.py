"""TD21 element (SPEC §3): running-sum semantics, known answers, chunk invariance, security."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from _relay_signals import balanced_fault_waveforms, batch_slices, stream_in_chunks
from grid_sim.system import DEFAULT_SYSTEM
from iq_relay.core import LOOPS, MODE_EXPIRED, InputError, TD21Element, TD21Settings, td21_initial_state, td21_step
from iq_relay.core._td21 import running_sum_initial_state, running_sum_step

S = DEFAULT_SYSTEM
FS = 5000.0
SETTINGS = TD21Settings.from_line(S.line, FS)
TS = 1.0 / FS


def run_sums(increments: np.ndarray, settings: TD21Settings = SETTINGS, window=None):
    """Running sums for hand-made ψ_op − ψ_rst sequences (one loop, copied to all six)."""
    base = 1e5  # ψ are magnitudes: put the difference on top of a common positive level
    psi_op = np.repeat((base + increments)[:, None], 6, axis=1)
    psi_rst = np.full_like(psi_op, base)
    window = np.ones(len(increments), bool) if window is None else window
    out, _ = running_sum_step(settings, running_sum_initial_state(), psi_op, psi_rst, window)
    return out.running_sum[:, 0], out.operated[0, :, 0], out.operated[1, :, 0]


def test_running_sum_activation_and_clamp():
    d = np.concatenate([-np.ones(10), np.ones(5) * 100.0, -np.ones(30) * 100.0, np.ones(5) * 100.0])
    e, _, _ = run_sums(d)
    # Trapezoidal increments of the difference, started at the first positive one, clamped at zero.
    expected, acc, prev = [], 0.0, 0.0
    for x in d:
        acc = max(0.0, acc + 0.5 * TS * (x + prev))
        prev = x
        expected.append(acc)
    np.testing.assert_allclose(e, expected, rtol=1e-12, atol=1e-12)
    assert (e[:10] == 0).all() and e[10] > 0 and (e >= 0).all()
    assert e[25] == 0.0 and e[-1] > 0.0


def test_time_criterion_counts_consecutive_samples_above_zero():
    d = np.concatenate([np.full(20, -50.0), np.full(2000, 5e3)])
    e, by_time, by_threshold = run_sums(d)
    first = np.flatnonzero(e > 0)[0]
    assert first == 20 and not by_time[:first + SETTINGS.trip_samples - 1].any()
    assert np.flatnonzero(by_time)[0] == first + SETTINGS.trip_samples - 1
    # The threshold criterion operates on the first sample above E_th, independently.
    assert np.flatnonzero(by_threshold)[0] == np.flatnonzero(e > SETTINGS.e_threshold_vs)[0]


def ripple(bias: float, n: int = 1000) -> np.ndarray:
    t = np.arange(n) * TS
    return 2e4 * np.sin(2 * math.pi * 100.0 * t) + bias


def test_100_hz_ripple_returning_to_zero_does_not_trip():
    # Mean slightly negative: the sum rises for most of a ripple period and is clamped back to zero.
    e, by_time, by_threshold = run_sums(ripple(-500.0))
    assert e.max() > 0.0 and not by_time.any() and not by_threshold.any()
    zeros = np.flatnonzero(e[100:] == 0.0)
    assert zeros.size and np.diff(zeros).max() <= SETTINGS.trip_samples  # back to zero every 10 ms


def test_100_hz_ripple_not_returning_to_zero_trips_by_time():
    # Mean positive: after the first period the sum no longer reaches zero.
    e, by_time, by_threshold = run_sums(ripple(+500.0))
    assert by_time.any()
    assert not by_threshold[:np.flatnonzero(by_time)[0]].any()  # the time criterion decides first
    k = np.flatnonzero(by_time)[0]
    assert (e[k - SETTINGS.trip_samples + 1:k + 1] > 0).all()


def test_closed_window_holds_sums_at_zero_and_drops_trips():
    d = np.full(200, 1e4)
    window = np.ones(200, bool)
    window[150:] = False
    e, by_time, _ = run_sums(d, window=window)
    assert by_time[149] and not by_time[150:].any() and (e[150:] == 0).all()


@pytest.mark.parametrize("freeze", [True, False])
@pytest.mark.parametrize("m_f", [0.2, 0.5, 0.7, 0.75])
def test_trips_for_solid_internal_faults_within_two_cycles(m_f, freeze):
    w = balanced_fault_waveforms(S, m_f=m_f, t_fault_s=0.1013, t_end_s=0.25)
    out = TD21Element(TD21Settings.from_line(S.line, FS, freeze_memory=freeze)).process(w.v, w.i)
    trips = [e for e in out.trips("time") if e.operate]
    assert trips and trips[0].sample - w.fault_sample <= 2 * 100
    tripped = {loop for e in trips for loop in e.loops}
    assert tripped == set(LOOPS)  # a balanced fault: every loop sees it
    assert trips[0].time_from_disturbance_s is not None and 0 < trips[0].time_from_disturbance_s < 0.04
    # The trips drop out when the memory window closes, and nothing trips after it.
    resets = [e for e in out.trips("time") if not e.operate]
    assert resets and set(resets[0].loops) == set(LOOPS)
    assert max(e.sample for e in trips) < resets[0].sample
    assert (out.mode[resets[0].sample] == MODE_EXPIRED)


@pytest.mark.parametrize("freeze", [True, False])
@pytest.mark.parametrize("m_f", [0.81, 0.9, 0.99])
def test_restrains_for_solid_external_faults(m_f, freeze):
    w = balanced_fault_waveforms(S, m_f=m_f, t_fault_s=0.1013, t_end_s=0.25)
    out = TD21Element(TD21Settings.from_line(S.line, FS, freeze_memory=freeze)).process(w.v, w.i)
    assert out.disturbance_sample is not None  # it saw the fault
    assert out.events == ()


FAULT = balanced_fault_waveforms(S, m_f=0.7, t_fault_s=0.0613, t_end_s=0.16)


@settings(max_examples=20, deadline=None)
@given(cuts=st.lists(st.integers(1, len(FAULT.t_s) - 1), max_size=15))
def test_chunk_invariance(cuts):
    whole, _ = td21_step(SETTINGS, td21_initial_state(SETTINGS), FAULT.v, FAULT.i)
    parts = stream_in_chunks(td21_step, SETTINGS, td21_initial_state(SETTINGS), FAULT.v, FAULT.i, cuts)
    events = [e for p in parts for e in p.events]
    for name in ("psi_op", "psi_rst", "running_sum", "mode"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name))
    for c in ("time", "threshold"):
        np.testing.assert_array_equal(np.concatenate([p.operated[c] for p in parts]), whole.operated[c])
    assert tuple(events) == whole.events and whole.events


def test_healthy_noisy_stream_never_trips_over_60_s():
    # 2 % noise (of the nominal peaks) on every sample: enough to open the window now and then.
    w = balanced_fault_waveforms(S, m_f=0.5, t_fault_s=None, t_end_s=60.0, noise_pu=0.02,
                                 rng=np.random.default_rng(7))
    element = TD21Element(SETTINGS)
    detections, events = set(), []
    for s in batch_slices(len(w.t_s), list(range(1000, len(w.t_s), 1000))):
        out = element.process(w.v[s], w.i[s])
        events += out.events
        if out.disturbance_sample is not None:
            detections.add(out.disturbance_sample)
    assert events == []
    assert detections  # the security came from ψ_rst, not from a silent detector


def test_reset_rearms_and_counts_from_reset():
    w = balanced_fault_waveforms(S, m_f=0.5, t_fault_s=0.1013, t_end_s=0.2)
    fresh = TD21Element(SETTINGS).process(w.v, w.i)
    element = TD21Element(SETTINGS)
    element.process(w.v[:1500] * 3.0, w.i[:1500])  # some other history
    element.reset()
    again = element.process(w.v, w.i)
    assert again.events == fresh.events and again.events
    # Nothing detected or tripped before the memory holds settled data.
    early = TD21Element(SETTINGS).process(w.v[:SETTINGS.frontend.arm_samples], w.i[:SETTINGS.frontend.arm_samples])
    assert early.events == () and early.disturbance_sample is None


def test_bad_input_raises():
    element = TD21Element(SETTINGS)
    v = np.zeros((5, 3))
    v[2, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        element.process(v, np.zeros((5, 3)))
    with pytest.raises(InputError, match="shape"):
        element.process(np.zeros((5, 2)), np.zeros((5, 2)))


def test_the_anti_aliasing_low_pass_is_scipy_s_butterworth_design() -> None:
    # Designed with numpy alone (core/_settings.py); scipy's own design is the reference.
    from scipy.signal import butter

    from iq_relay.core._settings import _lowpass_sos

    assert np.array_equal(_lowpass_sos(5000.0, 450.0), butter(3, 450.0, btype="low", fs=5000.0, output="sos"))
    for fs in (1000.0, 4000.0, 4800.0, 5000.0, 20000.0):
        for fc in np.linspace(1.0, 0.499 * fs, 200):
            ours, theirs = _lowpass_sos(fs, fc), butter(3, fc, btype="low", fs=fs, output="sos")
            assert ours.shape == theirs.shape and np.allclose(ours, theirs, rtol=0.0, atol=1e-15), (fs, fc)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 300), st.floats(0.0, 0.2))
def test_edge_events_of_a_long_batch_are_those_of_its_samples_one_by_one(seed: int, n: int, p_change: float) -> None:
    # A long batch takes a numpy path (the rows that change first); one sample at a time, the list path.
    from iq_relay.core._events import edge_events

    rng = np.random.default_rng(seed)
    flips = rng.random((n, 6)) < p_change
    previous = rng.random(6) < 0.5
    operated = np.logical_xor(previous, np.logical_xor.accumulate(flips, axis=0))
    whole = edge_events("td21.zone1", operated, previous, 1000, 5000.0, "time", 990)
    one_by_one = []
    last = previous
    for k in range(n):
        one_by_one += edge_events("td21.zone1", operated[k:k + 1], last, 1000 + k, 5000.0, "time", 990)
        last = operated[k]
    assert whole == one_by_one
