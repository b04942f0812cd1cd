"""TD21: the time-domain incremental-quantity distance element of SPEC §3, six loops.

Pipeline per batch: low-pass → p-cycle memory (Δx and the reference x(t − pT))
→ central difference (one sample of delay) → ψ_op, ψ_rst per loop → running
sums with clamp at zero → both trip criteria. The traces of output sample k
describe time k − 1 (the central difference needs sample k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ._errors import InputError
from ._element import StreamingElement
from ._events import TripEvent, edge_events, has_edges
from ._frontend import (MODE_EXPIRED, MODE_WINDOW, NON_FINITE, CentralDifferenceState, IncrementalState,
                        _central_difference_kernel, _incremental_kernel, _lowpass_kernel,
                        central_difference_initial_state, channels, check_shapes, incremental_initial_state,
                        lowpass_initial_state)
from ._settings import CRITERIA, TD21Settings

__all__ = [
    "ELEMENT_TD21",
    "RunningSumState",
    "RunningSumOutput",
    "running_sum_initial_state",
    "running_sum_step",
    "TD21State",
    "TD21Output",
    "td21_initial_state",
    "td21_step",
    "TD21Element",
]

ELEMENT_TD21 = "td21.zone1"


# --- running sums and the two trip criteria -------------------------------------------------

@dataclass(frozen=True)
class RunningSumState:
    running_sum: np.ndarray  # (6,) E, V·s
    previous_op: np.ndarray  # (6,) ψ_op of the previous sample (trapezoidal rule)
    previous_rst: np.ndarray  # (6,)
    positive_run: np.ndarray  # (6,) int64, consecutive samples with E > 0
    operated: np.ndarray  # (2, 6) bool, latched trips per criterion (CRITERIA order)


@dataclass(frozen=True)
class RunningSumOutput:
    running_sum: np.ndarray  # (n, 6)
    operated: np.ndarray  # (2, n, 6) bool: [time criterion, threshold criterion]


def running_sum_initial_state() -> RunningSumState:
    return RunningSumState(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6, np.int64),
                           np.zeros((2, 6), np.bool_))


def running_sum_step(settings: TD21Settings, state: RunningSumState, psi_op: np.ndarray,
                     psi_rst: np.ndarray, window_open: np.ndarray) -> tuple[RunningSumOutput, RunningSumState]:
    """E[n] = max(0, E[n−1] + Ts/2 (ψ_op[n] + ψ_op[n−1] − ψ_rst[n] − ψ_rst[n−1])) inside the window.

    Clamping from zero is the activation rule of SPEC §3: E stays at zero
    until the first positive increment, and never goes below zero. Outside
    the window (no disturbance, or memory expired) E is held at zero and the
    trips drop out.
    """
    e, prev_op, prev_rst = state.running_sum.copy(), state.previous_op.copy(), state.previous_rst.copy()
    run, operated = state.positive_run.copy(), state.operated.copy()
    e_out, operated_out = _running_sum_kernel(
        np.ascontiguousarray(psi_op), np.ascontiguousarray(psi_rst), np.ascontiguousarray(window_open),
        e, prev_op, prev_rst, run, operated, 1.0 / settings.fs_hz, settings.trip_samples,
        settings.e_threshold_vs)
    return RunningSumOutput(e_out, operated_out), RunningSumState(e, prev_op, prev_rst, run, operated)


@numba.njit(cache=True)
def _running_sum_kernel(psi_op, psi_rst, window_open, e, prev_op, prev_rst, run, operated,
                        ts_s, trip_samples, e_threshold):
    n_rows, n_loops = psi_op.shape
    e_out = np.empty((n_rows, n_loops))
    operated_out = np.empty((2, n_rows, n_loops), np.bool_)
    half_ts = 0.5 * ts_s
    for k in range(n_rows):
        for j in range(n_loops):
            if window_open[k]:
                total = e[j] + half_ts * (psi_op[k, j] + prev_op[j] - psi_rst[k, j] - prev_rst[j])
                e[j] = total if total > 0.0 else 0.0
                run[j] = run[j] + 1 if e[j] > 0.0 else 0
                # time criterion: above zero for trip_samples consecutive samples (≥ T_trip)
                if run[j] >= trip_samples:
                    operated[0, j] = True
                if e[j] > e_threshold:
                    operated[1, j] = True
            else:
                e[j] = 0.0
                run[j] = 0
                operated[0, j] = False
                operated[1, j] = False
            e_out[k, j] = e[j]
            operated_out[0, k, j] = operated[0, j]
            operated_out[1, k, j] = operated[1, j]
            prev_op[j] = psi_op[k, j]
            prev_rst[j] = psi_rst[k, j]
    return e_out, operated_out


# --- operating and restraining quantities ---------------------------------------------------

@numba.njit(cache=True)
def _psi_kernel(xm, dx, a_r1, a_r0, a_l1, a_l0, k_restraint):
    """ψ_op, ψ_rst (n, 6) from columns [Δv abc, Δi abc, v_ref abc, i_ref abc] and their derivatives."""
    n_rows = xm.shape[0]
    psi_op = np.empty((n_rows, 6))
    psi_rst = np.empty((n_rows, 6))
    for k in range(n_rows):
        for part in range(2):  # 0: incremental (op), 1: memory reference (rst)
            base = 6 * part
            i0 = (xm[k, base + 3] + xm[k, base + 4] + xm[k, base + 5]) / 3.0
            di0 = (dx[k, base + 3] + dx[k, base + 4] + dx[k, base + 5]) / 3.0
            for x in range(3):
                y = (x + 1) % 3
                v_x, i_x, d_x = xm[k, base + x], xm[k, base + 3 + x], dx[k, base + 3 + x]
                v_y, i_y, d_y = xm[k, base + y], xm[k, base + 3 + y], dx[k, base + 3 + y]
                # SPEC §3: drop to the reach point, residual-compensated for the LG loops
                lg = v_x - (a_r1 * i_x + a_r0 * i0 + a_l1 * d_x + a_l0 * di0)
                ll = (v_x - v_y) - (a_r1 * (i_x - i_y) + a_l1 * (d_x - d_y))
                if part == 0:
                    psi_op[k, x] = abs(lg)
                    psi_op[k, 3 + x] = abs(ll)
                else:
                    psi_rst[k, x] = k_restraint * abs(lg)
                    psi_rst[k, 3 + x] = k_restraint * abs(ll)
    return psi_op, psi_rst


# --- the element ----------------------------------------------------------------------------

@dataclass(frozen=True)
class TD21State:
    lowpass: np.ndarray  # sosfilt zi, (sections, 2, 6)
    incremental: IncrementalState
    difference: CentralDifferenceState
    running: RunningSumState


@dataclass(frozen=True)
class TD21Output:
    sample_start: int  # index of the batch's first sample since construction / reset
    psi_op: np.ndarray  # (n, 6), loop order LOOPS, V
    psi_rst: np.ndarray  # (n, 6), V
    running_sum: np.ndarray  # (n, 6), V·s
    operated: dict[str, np.ndarray]  # per criterion ("time", "threshold"): (n, 6) bool, latched
    mode: np.ndarray  # (n,) int8 memory state (MODE_*); window open where MODE_WINDOW
    events: tuple[TripEvent, ...]  # trips and resets of both criteria (field `criterion`)
    disturbance_sample: int | None  # latest detector pickup since reset
    window_expired: bool  # at the end of the batch: memory no longer pre-fault, no trip possible

    def trips(self, criterion: str) -> tuple[TripEvent, ...]:
        """The events of one criterion (the node publishes settings.criterion)."""
        return tuple(e for e in self.events if e.criterion == criterion)


def td21_initial_state(settings: TD21Settings) -> TD21State:
    fe = settings.frontend
    return TD21State(lowpass_initial_state(fe.sos, 6), incremental_initial_state(fe),
                     central_difference_initial_state(12), running_sum_initial_state())


def td21_step(settings: TD21Settings, state: TD21State, v: np.ndarray,
              i: np.ndarray) -> tuple[TD21Output, TD21State]:
    """Process a batch: v, i float64 (n, 3) phases a, b, c, primary V and A."""
    v, i = check_shapes(v, i)
    fe = settings.frontend
    inc, rs = state.incremental, state.running
    sample_start = int(inc.counters[0])
    # The kernel advances copies; the given state stays as it was.
    new = TD21State(state.lowpass.copy(), IncrementalState(inc.history.copy(), inc.frozen.copy(),
                                                           inc.counters.copy()),
                    CentralDifferenceState(state.difference.previous.copy()),
                    RunningSumState(rs.running_sum.copy(), rs.previous_op.copy(), rs.previous_rst.copy(),
                                    rs.positive_run.copy(), rs.operated.copy()))
    n_inc, n_rs = new.incremental, new.running
    psi_op, psi_rst, running_sum, operated, mode, finite, changed = _td21_kernel(
        v, i, fe.sos, new.lowpass, n_inc.history, n_inc.frozen, n_inc.counters, fe.detector_thresholds,
        new.difference.previous, n_rs.running_sum, n_rs.previous_op, n_rs.previous_rst, n_rs.positive_run,
        n_rs.operated, fe.memory_samples, fe.guard_samples, fe.hold_samples, fe.arm_samples,
        fe.freeze_memory, settings.fs_hz, settings.drop_coefficients, settings.trip_samples,
        settings.e_threshold_vs)
    if not finite:
        raise InputError(NON_FINITE)
    detection = int(n_inc.counters[2])
    events: list[TripEvent] = []
    if changed:
        for c, name in enumerate(CRITERIA):
            events += edge_events(ELEMENT_TD21, operated[c], rs.operated[c], sample_start, settings.fs_hz,
                                  name, detection)
        events.sort(key=lambda e: e.sample)
    out = TD21Output(sample_start, psi_op, psi_rst, running_sum,
                     {name: operated[c] for c, name in enumerate(CRITERIA)}, mode, tuple(events),
                     detection if detection >= 0 else None, bool(mode[-1] == MODE_EXPIRED))
    return out, new


@numba.njit(cache=True)
def _td21_kernel(v, i, sos, zi, history, frozen, counters, thresholds, previous, e, prev_op, prev_rst, run,
                 operated, memory, guard, hold, arm, freeze, fs_hz, drop, trip_samples, e_threshold):
    """The stages above in one compiled call (one dispatch per batch), advancing the state in place."""
    x, finite = channels(v, i)
    if not finite:
        empty = np.empty((0, 6))
        return empty, empty, empty, np.empty((2, 0, 6), np.bool_), np.empty(0, np.int8), False, False
    before = operated.copy()
    y = _lowpass_kernel(sos, zi, x)
    delta, reference, mode = _incremental_kernel(y, history, frozen, counters, thresholds, memory, guard, hold,
                                                 arm, freeze)
    mid, dxdt = _central_difference_kernel(previous, np.concatenate((delta, reference), axis=1), fs_hz)
    psi_op, psi_rst = _psi_kernel(mid, dxdt, drop[0], drop[1], drop[2], drop[3], drop[4])
    running_sum, operated_out = _running_sum_kernel(psi_op, psi_rst, mode == MODE_WINDOW, e, prev_op, prev_rst,
                                                    run, operated, 1.0 / fs_hz, trip_samples, e_threshold)
    return psi_op, psi_rst, running_sum, operated_out, mode, True, has_edges(operated_out, before)


class TD21Element(StreamingElement):
    """TD21 element (SPEC §3); output `TD21Output`."""

    _step = staticmethod(td21_step)
    _initial_state = staticmethod(td21_initial_state)
