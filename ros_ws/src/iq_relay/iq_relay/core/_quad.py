"""The phasor-based quadrilateral distance element of SPEC §4: six loops, zones 1 and 2.

Pipeline per batch: low-pass (the same anti-aliasing filter as TD21) →
optional mimic filter on the currents → full-cycle DFT → loop apparent
impedances with k0 → quadrilateral characteristic → security timers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np

from ._events import TripEvent, edge_events
from ._frontend import check_batch, loop_quantities, lowpass_initial_state, lowpass_step
from ._settings import QuadSettings, ZoneSettings

__all__ = [
    "ZONES",
    "zone_contains",
    "QuadState",
    "QuadOutput",
    "quad_initial_state",
    "quad_step",
    "QuadElement",
]

ZONES = ("zone1", "zone2")
_IS_GROUND_LOOP = np.array([True, True, True, False, False, False])


# --- characteristic -------------------------------------------------------------------------

def zone_contains(zone: ZoneSettings, z1_ohm: complex, z_ohm: np.ndarray,
                  ground_loop: np.ndarray | bool = True) -> np.ndarray:
    """Inside the quadrilateral? Any shape of z (NaN: outside); ground_loop broadcasts against z."""
    z = np.asarray(z_ohm, dtype=np.complex128)
    ground, z = np.broadcast_arrays(np.asarray(ground_loop, dtype=np.bool_), z)
    inside = _zone_kernel(np.ascontiguousarray(z).ravel(), np.ascontiguousarray(ground).ravel(),
                          zone.reach * z1_ohm, np.exp(1j * math.radians(zone.tilt_deg)),
                          np.exp(-1j * np.angle(z1_ohm)), zone.r_lg_ohm, zone.r_ll_ohm, zone.r_left_ohm,
                          math.radians(zone.dir_min_deg), math.radians(zone.dir_max_deg))
    return inside.reshape(z.shape)


@numba.njit(cache=True)
def _zone_kernel(z, ground, z_reach, tilt, line_rotation, r_lg, r_ll, r_left, dir_min, dir_max):
    inside = np.empty(z.shape[0], np.bool_)
    for k in range(z.shape[0]):
        zk = z[k]
        r_right = r_lg if ground[k] else r_ll
        if not (math.isfinite(zk.real) and math.isfinite(zk.imag)):
            inside[k] = False
            continue
        angle = math.atan2(zk.imag, zk.real)
        inside[k] = (((zk - z_reach) * tilt).imag <= 0.0  # reactance line through m·Z1, tilted
                     and ((zk - r_right) * line_rotation).imag >= 0.0  # right blinder
                     and ((zk + r_left) * line_rotation).imag <= 0.0  # left blinder
                     and dir_min <= angle <= dir_max)  # forward directional boundary
    return inside


# --- phasors --------------------------------------------------------------------------------

@numba.njit(cache=True)
def _dft_kernel(x, ring, sums, counter, twiddle, scale):
    """Full-cycle DFT, recursive, referred to the absolute sample index (phasors do not rotate).

    The running sums are recomputed exactly from the window once per cycle, at
    a fixed phase of the absolute index, so rounding does not accumulate and
    the result does not depend on how the stream is cut into batches.
    """
    n_rows, n_ch = x.shape
    size = ring.shape[0]
    out = np.empty((n_rows, n_ch), np.complex128)
    n = counter[0]
    for k in range(n_rows):
        j = n % size
        w = twiddle[j]
        for c in range(n_ch):
            sums[c] += (x[k, c] - ring[j, c]) * w
            ring[j, c] = x[k, c]
        if j == size - 1:
            for c in range(n_ch):
                s = 0j
                for q in range(size):
                    s += ring[q, c] * twiddle[q]
                sums[c] = s
        for c in range(n_ch):
            out[k, c] = sums[c] * scale
        n += 1
    counter[0] = n
    return out


@numba.njit(cache=True)
def _timer_kernel(pickup, run, delay_samples):
    """Operated while a loop has been inside for delay_samples consecutive samples."""
    n_rows, n_loops = pickup.shape
    operated = np.empty((n_rows, n_loops), np.bool_)
    for k in range(n_rows):
        for j in range(n_loops):
            run[j] = run[j] + 1 if pickup[k, j] else 0
            operated[k, j] = run[j] >= delay_samples
    return operated


@lru_cache(maxsize=8)
def _twiddle(n: int) -> np.ndarray:
    return np.exp(-2j * math.pi * np.arange(n) / n)


def _mimic(settings: QuadSettings) -> tuple[float, complex]:
    """Mimic filter y[k] = K ((1 + a) x[k] − a x[k−1]), a = τ/Ts matched to the line angle.

    It cancels a DC offset decaying with the line's L/R; returns a and its
    fundamental-frequency response, divided out of the phasors so the
    filter changes neither magnitude nor angle at 50 Hz.
    """
    a = (settings.l1_h / settings.r1_ohm) * settings.fs_hz
    response = (1.0 + a) - a * np.exp(-2j * math.pi * settings.f_hz / settings.fs_hz)
    return a, complex(response)


# --- the element ----------------------------------------------------------------------------

@dataclass(frozen=True)
class QuadState:
    lowpass: np.ndarray  # sosfilt zi (sections, 2, 6)
    previous_current: np.ndarray  # (3,) last filtered current sample (mimic)
    dft_ring: np.ndarray  # (N, 6) last cycle of filtered v, i
    dft_sums: np.ndarray  # (6,) complex
    counter: np.ndarray  # [n_total]
    runs: np.ndarray  # (2, 6) int64, consecutive samples inside, per zone
    operated: np.ndarray  # (2, 6) bool at the end of the previous batch


@dataclass(frozen=True)
class QuadOutput:
    sample_start: int
    voltage_phasors: np.ndarray  # (n, 3) complex, V RMS, phase reference: cos(ω k Ts) of sample k
    current_phasors: np.ndarray  # (n, 3) complex, A RMS
    apparent_impedance: np.ndarray  # (n, 6) complex Ω, NaN below the current supervision
    pickup: dict[str, np.ndarray]  # "zone1", "zone2": (n, 6) bool, inside (once armed)
    operated: dict[str, np.ndarray]  # (n, 6) bool, inside for the zone's delay
    events: tuple[TripEvent, ...]  # "quad.zone1", "quad.zone2": operate and reset edges


def quad_initial_state(settings: QuadSettings) -> QuadState:
    n = settings.samples_per_cycle
    return QuadState(lowpass_initial_state(settings.sos, 6), np.zeros(3), np.zeros((n, 6)),
                     np.zeros(6, np.complex128), np.zeros(1, np.int64), np.zeros((2, 6), np.int64),
                     np.zeros((2, 6), np.bool_))


def quad_step(settings: QuadSettings, state: QuadState, v: np.ndarray,
              i: np.ndarray) -> tuple[QuadOutput, QuadState]:
    """Process a batch: v, i float64 (n, 3) phases a, b, c, primary V and A."""
    v, i = check_batch(v, i)
    sample_start = int(state.counter[0])
    x, lowpass = lowpass_step(settings.sos, state.lowpass, np.concatenate((v, i), axis=1))
    previous_current = state.previous_current
    if settings.mimic:
        a, response = _mimic(settings)
        currents = np.concatenate((previous_current[None, :], x[:, 3:]))
        previous_current = x[-1, 3:].copy()
        x[:, 3:] = (1.0 + a) * currents[1:] - a * currents[:-1]
    n = settings.samples_per_cycle
    ring, sums, counter = state.dft_ring.copy(), state.dft_sums.copy(), state.counter.copy()
    phasors = _dft_kernel(x, ring, sums, counter, _twiddle(n), math.sqrt(2.0) / n)
    v_ph, i_ph = phasors[:, :3], phasors[:, 3:]
    if settings.mimic:
        i_ph = i_ph / response
    i_loop = loop_quantities(i_ph)
    i_loop[:, :3] += settings.k0 * (i_ph[:, 0] + i_ph[:, 1] + i_ph[:, 2])[:, None]  # k0·3I0
    supervised = np.abs(i_loop) >= settings.i_min_a
    z = np.where(supervised, loop_quantities(v_ph) / np.where(supervised, i_loop, 1.0), np.nan + 0j)
    armed = (sample_start + np.arange(len(z)) >= settings.arm_samples)[:, None]
    runs = state.runs.copy()
    pickup, operated, events = {}, {}, []
    for zi, name in enumerate(ZONES):
        zone = getattr(settings, name)
        pickup[name] = zone_contains(zone, settings.z1_ohm, z, _IS_GROUND_LOOP) & armed
        # A zero delay still needs the loop inside at that sample.
        delay = max(1, int(round(zone.delay_s * settings.fs_hz)))
        operated[name] = _timer_kernel(pickup[name], runs[zi], delay)
        events += edge_events(f"quad.{name}", operated[name], state.operated[zi], sample_start,
                              settings.fs_hz)
    events.sort(key=lambda e: e.sample)
    last = np.stack([operated[name][-1] for name in ZONES])
    out = QuadOutput(sample_start, v_ph, i_ph, z, pickup, operated, tuple(events))
    return out, QuadState(lowpass, previous_current, ring, sums, counter, runs, last)


class QuadElement:
    """Stateful convenience wrapper: `process(v, i)` batch after batch, `reset()` after bad data."""

    def __init__(self, settings: QuadSettings) -> None:
        self.settings = settings
        self.state = quad_initial_state(settings)

    def process(self, v: np.ndarray, i: np.ndarray) -> QuadOutput:
        out, self.state = quad_step(self.settings, self.state, v, i)
        return out

    def reset(self) -> None:
        """Forget all history; the element re-arms after one DFT window of settled data."""
        self.state = quad_initial_state(self.settings)
