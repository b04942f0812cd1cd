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

from ._events import TripEvent, edge_events
from ._frontend import (MODE_EXPIRED, CentralDifferenceState, IncrementalState,
                        central_difference_initial_state, central_difference_step, check_batch,
                        incremental_initial_state, incremental_step, lowpass_initial_state, lowpass_step)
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
    v, i = check_batch(v, i)
    fe = settings.frontend
    sample_start = int(state.incremental.counters[0])
    x, lowpass = lowpass_step(fe.sos, state.lowpass, np.concatenate((v, i), axis=1))
    inc, incremental = incremental_step(fe, state.incremental, x)
    xm, dx, difference = central_difference_step(
        state.difference, np.concatenate((inc.delta, inc.reference), axis=1), settings.fs_hz)
    m = settings.reach
    psi_op, psi_rst = _psi_kernel(xm, dx, m * settings.r1_ohm, m * (settings.r0_ohm - settings.r1_ohm),
                                  m * settings.l1_h, m * (settings.l0_h - settings.l1_h),
                                  settings.k_restraint)
    rs, running = running_sum_step(settings, state.running, psi_op, psi_rst, inc.window_open)
    operated = {name: rs.operated[c] for c, name in enumerate(CRITERIA)}
    events: list[TripEvent] = []
    for c, name in enumerate(CRITERIA):
        events += edge_events(ELEMENT_TD21, rs.operated[c], state.running.operated[c], sample_start,
                              settings.fs_hz, name, inc.detection_sample)
    events.sort(key=lambda e: e.sample)
    out = TD21Output(sample_start, psi_op, psi_rst, rs.running_sum, operated, inc.mode, tuple(events),
                     inc.detection_sample if inc.detection_sample >= 0 else None,
                     bool(inc.mode[-1] == MODE_EXPIRED))
    return out, TD21State(lowpass, incremental, difference, running)


class TD21Element:
    """Stateful convenience wrapper: `process(v, i)` batch after batch, `reset()` after bad data."""

    def __init__(self, settings: TD21Settings) -> None:
        self.settings = settings
        self.state = td21_initial_state(settings)

    def process(self, v: np.ndarray, i: np.ndarray) -> TD21Output:
        out, self.state = td21_step(self.settings, self.state, v, i)
        return out

    def reset(self) -> None:
        """Forget all history; the element re-arms once its memory holds settled data again."""
        self.state = td21_initial_state(self.settings)
