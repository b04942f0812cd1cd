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

from ._errors import InputError
from ._element import StreamingElement
from ._events import TripEvent, edge_events, has_edges
from ._frontend import NON_FINITE, _lowpass_kernel, channels, check_shapes, lowpass_initial_state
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


# --- characteristic -------------------------------------------------------------------------

def zone_contains(zone: ZoneSettings, z1_ohm: complex, z_ohm: np.ndarray,
                  ground_loop: np.ndarray | bool = True) -> np.ndarray:
    """Inside the quadrilateral? Any shape of z (NaN: outside); ground_loop broadcasts against z."""
    z = np.asarray(z_ohm, dtype=np.complex128)
    ground, z = np.broadcast_arrays(np.asarray(ground_loop, dtype=np.bool_), z)
    inside = _zone_kernel(np.ascontiguousarray(z).ravel(), np.ascontiguousarray(ground).ravel(),
                          _zone_parameters(zone, z1_ohm))
    return inside.reshape(z.shape)


def _zone_parameters(zone: ZoneSettings, z1_ohm: complex) -> np.ndarray:
    """The zone as numbers for the compiled test: reach point, rotations by tilt, line and directional angles."""
    reach = zone.reach * z1_ohm
    tilt = np.exp(1j * math.radians(zone.tilt_deg))
    line = np.exp(-1j * np.angle(z1_ohm))
    lo, hi = np.exp(-1j * math.radians(zone.dir_min_deg)), np.exp(-1j * math.radians(zone.dir_max_deg))
    wedge = float(zone.dir_max_deg - zone.dir_min_deg < 180.0)
    return np.array([reach.real, reach.imag, tilt.real, tilt.imag, line.real, line.imag, zone.r_lg_ohm,
                     zone.r_ll_ohm, zone.r_left_ohm, math.radians(zone.dir_min_deg),
                     math.radians(zone.dir_max_deg), lo.real, lo.imag, hi.real, hi.imag, wedge])


@numba.njit(cache=True)
def _inside(z, ground, p):
    if not (math.isfinite(z.real) and math.isfinite(z.imag)):
        return False
    if ((z - complex(p[0], p[1])) * complex(p[2], p[3])).imag > 0.0:  # above the tilted reactance line
        return False
    line = complex(p[4], p[5])
    r_right = p[6] if ground else p[7]
    if ((z - r_right) * line).imag < 0.0 or ((z + p[8]) * line).imag > 0.0:  # outside the blinders
        return False
    if p[15] > 0.0:
        # Directional boundary spanning less than 180°: two half-planes, no arctangent needed.
        return (z * complex(p[11], p[12])).imag >= 0.0 and (z * complex(p[13], p[14])).imag <= 0.0
    return p[9] <= math.atan2(z.imag, z.real) <= p[10]


@numba.njit(cache=True)
def _zone_kernel(z, ground, p):
    inside = np.empty(z.shape[0], np.bool_)
    for k in range(z.shape[0]):
        inside[k] = _inside(z[k], ground[k], p)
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
    v, i = check_shapes(v, i)
    sample_start = int(state.counter[0])
    zones, delays, mimic_a, mimic_response = _constants(settings)
    n = settings.samples_per_cycle
    # The kernel advances copies; the given state stays as it was.
    new = QuadState(state.lowpass.copy(), state.previous_current.copy(), state.dft_ring.copy(),
                    state.dft_sums.copy(), state.counter.copy(), state.runs.copy(), state.operated.copy())
    v_ph, i_ph, z, pickup, operated, finite, changed = _quad_kernel(
        v, i, settings.sos, new.lowpass, new.previous_current, new.dft_ring, new.dft_sums, new.counter,
        _twiddle(n), math.sqrt(2.0) / n, settings.mimic, mimic_a, mimic_response, settings.k0, settings.i_min_a,
        settings.arm_samples, zones, delays, new.runs, new.operated)
    if not finite:
        raise InputError(NON_FINITE)
    events: list[TripEvent] = []
    if changed:
        for zi, name in enumerate(ZONES):
            events += edge_events(f"quad.{name}", operated[zi], state.operated[zi], sample_start, settings.fs_hz)
        events.sort(key=lambda e: e.sample)
    out = QuadOutput(sample_start, v_ph, i_ph, z, {name: pickup[zi] for zi, name in enumerate(ZONES)},
                     {name: operated[zi] for zi, name in enumerate(ZONES)}, tuple(events))
    return out, new


@lru_cache(maxsize=16)
def _constants(settings: QuadSettings) -> tuple[np.ndarray, np.ndarray, float, complex]:
    """Per-settings numbers of the compiled kernel: zone parameters, delays (samples), mimic a and response."""
    zones = np.stack([_zone_parameters(getattr(settings, name), settings.z1_ohm) for name in ZONES])
    # A zero delay still needs the loop inside at that sample.
    delays = np.array([max(1, int(round(getattr(settings, name).delay_s * settings.fs_hz))) for name in ZONES])
    return (zones, delays) + _mimic(settings)


@numba.njit(cache=True)
def _quad_kernel(v, i, sos, zi, previous_current, ring, sums, counter, twiddle, scale, mimic, mimic_a,
                 mimic_response, k0, i_min, arm, zones, delays, runs, last_operated):
    """Low-pass, mimic, DFT, loop impedances, zones and timers in one compiled call, state in place."""
    x, finite = channels(v, i)
    n_rows = x.shape[0]
    if not finite:
        empty = np.empty((0, 3), np.complex128)
        flags = np.empty((2, 0, 6), np.bool_)
        return empty, empty, np.empty((0, 6), np.complex128), flags, flags, False, False
    start = counter[0]
    y = _lowpass_kernel(sos, zi, x)
    if mimic:
        for k in range(n_rows):
            for c in range(3):
                current = y[k, 3 + c]
                y[k, 3 + c] = (1.0 + mimic_a) * current - mimic_a * previous_current[c]
                previous_current[c] = current
    phasors = _dft_kernel(y, ring, sums, counter, twiddle, scale)
    v_ph = phasors[:, :3].copy()
    i_ph = phasors[:, 3:].copy()
    if mimic:
        i_ph /= mimic_response
    z = np.empty((n_rows, 6), np.complex128)
    pickup = np.zeros((2, n_rows, 6), np.bool_)
    for k in range(n_rows):
        residual = k0 * (i_ph[k, 0] + i_ph[k, 1] + i_ph[k, 2])  # k0·3I0
        for x_ in range(3):
            y_ = (x_ + 1) % 3
            for loop, volts, amps in ((x_, v_ph[k, x_], i_ph[k, x_] + residual),
                                      (3 + x_, v_ph[k, x_] - v_ph[k, y_], i_ph[k, x_] - i_ph[k, y_])):
                z[k, loop] = volts / amps if abs(amps) >= i_min else complex(np.nan, np.nan)
                if start + k >= arm:
                    for zone in range(2):
                        pickup[zone, k, loop] = _inside(z[k, loop], loop < 3, zones[zone])
    before = last_operated.copy()
    operated = np.empty((2, n_rows, 6), np.bool_)
    for zone in range(2):
        operated[zone] = _timer_kernel(pickup[zone], runs[zone], delays[zone])
        last_operated[zone] = operated[zone, n_rows - 1]
    return v_ph, i_ph, z, pickup, operated, True, has_edges(operated, before)


class QuadElement(StreamingElement):
    """Quadrilateral element (SPEC §4); output `QuadOutput`."""

    _step = staticmethod(quad_step)
    _initial_state = staticmethod(quad_initial_state)
