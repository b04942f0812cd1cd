"""Front end shared by the relay elements (SPEC §2–§3), as streaming stages.

Every stage takes a batch and its state and returns its outputs and the next
state, as `scipy.signal.sosfilt(..., zi=zi)` does; states are never changed in
place, so any partition of a signal into batches gives the same result, and
a state can be kept to replay from.

Channel layout of the 6-channel stages: va, vb, vc, ia, ib, ic (primary V, A).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ._errors import InputError
from ._settings import FrontEndSettings

__all__ = [
    "LOOPS",
    "loop_quantities",
    "check_shapes",
    "channels",
    "NON_FINITE",
    "lowpass_initial_state",
    "lowpass_step",
    "IncrementalState",
    "IncrementalOutput",
    "incremental_initial_state",
    "incremental_step",
    "CentralDifferenceState",
    "central_difference_initial_state",
    "central_difference_step",
    "MODE_WARMUP",
    "MODE_ARMED",
    "MODE_WINDOW",
    "MODE_EXPIRED",
]

# Loop order of every (n, 6) output: three phase-to-ground, three phase-to-phase loops.
LOOPS = ("AG", "BG", "CG", "AB", "BC", "CA")

# States of the incremental-quantity memory.
MODE_WARMUP = 0  # after reset: filter settling, memory filling; nothing may trip
MODE_ARMED = 1  # memory valid, detector watching
MODE_WINDOW = 2  # disturbance detected, the reference is pre-fault data
MODE_EXPIRED = 3  # reference no longer pre-fault; waits for a quiet memory length to re-arm


def loop_quantities(x: np.ndarray) -> np.ndarray:
    """Phase quantities (n, 3) → loop quantities (n, 6): x_a, x_b, x_c, x_ab, x_bc, x_ca."""
    return np.concatenate((x, x - np.roll(x, -1, axis=1)), axis=1)


def check_shapes(v: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float64 (n, 3) voltage and current batches of the same length; else `InputError`.

    The compiled kernels check for NaN and Inf (see `channels`), and the
    element raises `NON_FINITE` when they find any.
    """
    v = np.asarray(v, dtype=np.float64)
    i = np.asarray(i, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape != i.shape or v.shape[0] < 1:
        raise InputError(f"v and i must both have shape (n >= 1, 3); got {v.shape} and {i.shape}")
    return v, i


NON_FINITE = "v or i contains NaN or Inf; reset() the element and feed valid data"


@numba.njit(cache=True)
def channels(v, i):
    """The (n, 6) array [v abc, i abc] and whether every value is finite."""
    n_rows = v.shape[0]
    x = np.empty((n_rows, 6))
    finite = True
    for k in range(n_rows):
        for c in range(3):
            x[k, c] = v[k, c]
            x[k, 3 + c] = i[k, c]
            if not (math.isfinite(v[k, c]) and math.isfinite(i[k, c])):
                finite = False
    return x, finite


# --- low-pass filter (SPEC §2) --------------------------------------------------------------

def lowpass_initial_state(sos: np.ndarray, n_channels: int) -> np.ndarray:
    """Filter at rest, zi (sections, 2, channels); the elements do not trip before FILTER_SETTLE_S."""
    return np.zeros((sos.shape[0], 2, n_channels))


def lowpass_step(sos: np.ndarray, zi: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Filter a batch (n, channels) along time, as sosfilt(sos, x, axis=0, zi=zi); returns (y, next zi)."""
    zi = zi.copy()
    return _lowpass_kernel(sos, zi, np.ascontiguousarray(x, dtype=np.float64)), zi


@numba.njit(cache=True)
def _lowpass_kernel(sos, zi, x):
    """Cascaded biquads, transposed direct form II (sosfilt's recursion), zi updated in place.

    Written out rather than calling sosfilt: its per-call overhead is tens of
    µs, too much for the 5-sample batches of the live stream.
    """
    n_rows, n_ch = x.shape
    y = np.empty_like(x)
    for k in range(n_rows):
        for c in range(n_ch):
            value = x[k, c]
            for s in range(sos.shape[0]):
                out = sos[s, 0] * value + zi[s, 0, c]
                zi[s, 0, c] = sos[s, 1] * value - sos[s, 4] * out + zi[s, 1, c]
                zi[s, 1, c] = sos[s, 2] * value - sos[s, 5] * out
                value = out
            y[k, c] = value
    return y


# --- incremental quantities with the p-cycle memory (SPEC §2, §3) ---------------------------

@dataclass(frozen=True)
class IncrementalState:
    history: np.ndarray  # (memory + guard + 1, 6) ring buffer of the last samples, by absolute index
    frozen: np.ndarray  # (memory, 6) the pre-fault cycles repeated while the memory is frozen
    # n_total, mode, detection sample, freeze start, window end (exclusive), quiet run length
    counters: np.ndarray


@dataclass(frozen=True)
class IncrementalOutput:
    delta: np.ndarray  # (n, 6) x(t) − reference
    reference: np.ndarray  # (n, 6) x(t − pT), or the frozen pre-fault cycles
    mode: np.ndarray  # (n,) int8, MODE_* at each sample
    detection_sample: int  # latest detection since reset (−1: none)

    @property
    def window_open(self) -> np.ndarray:
        return self.mode == MODE_WINDOW


def incremental_initial_state(settings: FrontEndSettings) -> IncrementalState:
    memory = settings.memory_samples
    counters = np.array([0, MODE_WARMUP, -1, -1, -1, 0], dtype=np.int64)
    return IncrementalState(np.zeros((memory + settings.guard_samples + 1, 6)), np.zeros((memory, 6)),
                            counters)


def incremental_step(settings: FrontEndSettings, state: IncrementalState,
                     x: np.ndarray) -> tuple[IncrementalOutput, IncrementalState]:
    """Δx = x(t) − x(t − pT) for a (n, 6) batch of filtered v and i, with detector and freeze."""
    history, frozen, counters = state.history.copy(), state.frozen.copy(), state.counters.copy()
    delta, reference, mode = _incremental_kernel(
        np.ascontiguousarray(x), history, frozen, counters, settings.detector_thresholds, settings.memory_samples,
        settings.guard_samples, settings.hold_samples, settings.arm_samples, settings.freeze_memory)
    return (IncrementalOutput(delta, reference, mode, int(counters[2])),
            IncrementalState(history, frozen, counters))


@numba.njit(cache=True)
def _incremental_kernel(x, history, frozen, counters, thresholds, memory, guard, hold, arm, freeze):
    n_rows, n_ch = x.shape
    size = history.shape[0]
    delta = np.empty_like(x)
    reference = np.empty_like(x)
    mode_out = np.empty(n_rows, np.int8)
    n, mode, detection, freeze_start, window_end, quiet = (
        counters[0], counters[1], counters[2], counters[3], counters[4], counters[5])
    for k in range(n_rows):
        if mode == MODE_WINDOW and n >= window_end:
            mode = MODE_EXPIRED
            quiet = 0
        if mode == MODE_WINDOW and freeze:
            row = (n - freeze_start) % memory
            for c in range(n_ch):
                reference[k, c] = frozen[row, c]
        else:
            row = (n - memory + size) % size
            for c in range(n_ch):
                reference[k, c] = history[row, c]
        exceeded = False
        for c in range(n_ch):
            d = x[k, c] - reference[k, c]
            delta[k, c] = d
            if abs(d) > thresholds[c]:
                exceeded = True
        if mode == MODE_WARMUP and n >= arm:
            mode = MODE_ARMED
        if mode == MODE_ARMED and exceeded:
            detection = n
            # The fault may have begun a few samples before the detector saw it.
            freeze_start = n - guard
            if freeze:
                # Samples freeze_start - memory ... freeze_start - 1, still in the ring buffer.
                for j in range(memory):
                    row = (freeze_start - memory + j + size) % size
                    for c in range(n_ch):
                        frozen[j, c] = history[row, c]
                window_end = n + hold
            else:
                # x(t − pT) stays pre-fault until one memory length after the start.
                window_end = freeze_start + memory
            mode = MODE_WINDOW
        elif mode == MODE_EXPIRED:
            quiet = 0 if exceeded else quiet + 1
            # A whole memory length without increments: the memory holds a steady state again.
            if quiet >= memory:
                mode = MODE_ARMED
        mode_out[k] = mode
        row = n % size
        for c in range(n_ch):
            history[row, c] = x[k, c]
        n += 1
    counters[0], counters[1], counters[2], counters[3], counters[4], counters[5] = (
        n, mode, detection, freeze_start, window_end, quiet)
    return delta, reference, mode_out


# --- central difference (SPEC §2) -----------------------------------------------------------

@dataclass(frozen=True)
class CentralDifferenceState:
    previous: np.ndarray  # (2, channels): the two samples before the batch


def central_difference_initial_state(n_channels: int) -> CentralDifferenceState:
    return CentralDifferenceState(np.zeros((2, n_channels)))


def central_difference_step(state: CentralDifferenceState, x: np.ndarray,
                            fs_hz: float) -> tuple[np.ndarray, np.ndarray, CentralDifferenceState]:
    """(x[k−1], (x[k] − x[k−2]) / (2 Ts)) for each input sample k: one sample of delay."""
    previous = state.previous.copy()
    mid, dxdt = _central_difference_kernel(previous, np.ascontiguousarray(x, dtype=np.float64), fs_hz)
    return mid, dxdt, CentralDifferenceState(previous)


@numba.njit(cache=True)
def _central_difference_kernel(previous, x, fs_hz):
    n_rows, n_ch = x.shape
    mid = np.empty_like(x)
    dxdt = np.empty_like(x)
    half_fs = 0.5 * fs_hz
    for k in range(n_rows):
        for c in range(n_ch):
            mid[k, c] = previous[1, c]
            dxdt[k, c] = (x[k, c] - previous[0, c]) * half_fs
            previous[0, c] = previous[1, c]
            previous[1, c] = x[k, c]
    return mid, dxdt
