"""Transposed line sections: modal Bergeron model with lumped losses, or one lumped pi section.

An ideally transposed line decouples exactly into a zero (ground) mode and two
identical aerial modes under the orthonormal Clarke transformation, so each
mode is a single-conductor line. Each mode is a Bergeron (lossless
travelling-wave) line with its series resistance lumped as EMTP does (R/4 at
each end, R/2 in the middle), Dommel's formulation (EMTP Theory Book, §4.2.2):

    i_km(t) = v_k(t) / Z + I_k(t - τ),       Z = Zc + R/4,  h = (Zc - R/4) / (Zc + R/4)
    I_k(t - τ) = -(1 + h)/2 · a_m(t - τ) - (1 - h)/2 · a_k(t - τ),   a_x = v_x / Z + h · i_x

where i_x is the current from node x into the line. τ is in general not a
multiple of the step; the history is interpolated linearly, which needs
τ ≥ dt. Shorter sections (a fault near a line end) become one pi section,
accurate because such a section is electrically short at every frequency the
relay sees; a section that is neither is rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from grid_sim.system import LineData

from ._errors import ScenarioError

__all__ = [
    "Q_CLARKE",
    "phase_matrix",
    "BergeronSection",
    "LumpedSection",
    "line_section",
    "rl_companion",
    "bergeron_history",
    "bergeron_history_at",
    "bergeron_store",
    "bergeron_store_at",
]

# Orthonormal Clarke transformation, columns = modes (0, α, β): v_abc = Q v_mode, Q⁻¹ = Qᵀ,
# so currents transform with the same matrix and modal powers add up to the phase power.
Q_CLARKE = np.array([
    [1.0 / math.sqrt(3.0), math.sqrt(2.0 / 3.0), 0.0],
    [1.0 / math.sqrt(3.0), -1.0 / math.sqrt(6.0), 1.0 / math.sqrt(2.0)],
    [1.0 / math.sqrt(3.0), -1.0 / math.sqrt(6.0), -1.0 / math.sqrt(2.0)],
])

# A pi section replaces a travelling-wave section only while it is electrically
# short at the output Nyquist frequency: βℓ ≤ 0.2 rad keeps the pi's series-impedance
# error (≈ (βℓ)²/6) below 0.7 % over the whole band the relay receives.
_PI_MAX_ELECTRICAL_LENGTH_RAD = 0.2


def phase_matrix(zero: float, positive: float) -> np.ndarray:
    """3x3 phase-domain matrix of a transposed element from its sequence values."""
    return Q_CLARKE @ np.diag([zero, positive, positive]) @ Q_CLARKE.T


def rl_companion(r: np.ndarray, l: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Trapezoidal companion of a coupled series R-L branch: i_n = A u_n + h_n, h_{n+1} = A u_n + B i_n.

    From u_n + u_{n-1} = R (i_n + i_{n-1}) + (2L/dt)(i_n - i_{n-1}).
    """
    a = np.linalg.inv(r + 2.0 * l / dt_s)
    return a, a @ (2.0 * l / dt_s - r)


@dataclass(frozen=True)
class BergeronSection:
    """Modal Bergeron data of one section; arrays over modes (0, α, β)."""

    length_km: float
    zc_ohm: np.ndarray  # surge impedance per mode
    tau_s: np.ndarray  # travel time per mode
    r_ohm: np.ndarray  # total series resistance per mode (lumped R/4, R/2, R/4)
    dt_s: float

    @property
    def z_ohm(self) -> np.ndarray:
        return self.zc_ohm + self.r_ohm / 4.0

    @property
    def h(self) -> np.ndarray:
        return (self.zc_ohm - self.r_ohm / 4.0) / (self.zc_ohm + self.r_ohm / 4.0)

    @property
    def delay_steps(self) -> np.ndarray:
        """Integer part of τ/dt (≥ 1)."""
        return np.floor(self.tau_s / self.dt_s).astype(np.int64)

    @property
    def delay_frac(self) -> np.ndarray:
        return self.tau_s / self.dt_s - self.delay_steps

    @property
    def buffer_len(self) -> int:
        return int(self.delay_steps.max()) + 2

    def end_conductance(self) -> np.ndarray:
        """Phase-domain Norton conductance seen at either end."""
        return Q_CLARKE @ np.diag(1.0 / self.z_ohm) @ Q_CLARKE.T


@dataclass(frozen=True)
class LumpedSection:
    """One pi section (or a series R-L when the line has no capacitance), phase domain."""

    length_km: float
    r_ohm: np.ndarray  # 3x3 series resistance
    l_h: np.ndarray  # 3x3 series inductance
    c_half_f: np.ndarray  # 3x3 shunt capacitance at each end (half the section's)


def _modes(line: LineData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = np.array([line.r0_ohm_per_km, line.r1_ohm_per_km, line.r1_ohm_per_km])
    l = np.array([line.l0_h_per_km, line.l1_h_per_km, line.l1_h_per_km])
    c = np.array([line.c0_f_per_km, line.c1_f_per_km, line.c1_f_per_km])
    return r, l, c


def line_section(line: LineData, length_km: float, dt_s: float,
                 f_band_hz: float) -> BergeronSection | LumpedSection:
    """The model of one section of `line`: Bergeron where τ ≥ dt, else a pi section if it is short enough.

    f_band_hz is the highest frequency that must be right (the output Nyquist frequency).
    """
    if not length_km > 0.0:
        raise ScenarioError(f"line section length must be > 0 km, got {length_km!r}")
    r, l, c = _modes(line)
    if np.all(c == 0.0):
        # Without capacitance a line is exactly a series R-L: no wave, no approximation.
        return _lumped(r, l, c, length_km)
    if np.any(c == 0.0):
        raise ScenarioError("line capacitance must be zero in both sequences or in neither")
    tau = length_km * np.sqrt(l * c)
    if tau.min() >= dt_s:
        return BergeronSection(length_km=length_km, zc_ohm=np.sqrt(l / c), tau_s=tau,
                               r_ohm=r * length_km, dt_s=dt_s)
    electrical_length = 2.0 * math.pi * f_band_hz * tau.max()
    if electrical_length > _PI_MAX_ELECTRICAL_LENGTH_RAD:
        raise ScenarioError(
            f"time step {dt_s * 1e6:.3g} µs cannot resolve the {length_km:.4g} km line section: its "
            f"travel time {tau.min() * 1e6:.3g} µs is shorter than the step (no travelling-wave model) and it "
            f"is too long for one pi section at {f_band_hz:.0f} Hz (βℓ = {electrical_length:.2f} rad > "
            f"{_PI_MAX_ELECTRICAL_LENGTH_RAD}); use a step ≤ {tau.min() * 1e6:.3g} µs")
    return _lumped(r, l, c, length_km)


def _lumped(r: np.ndarray, l: np.ndarray, c: np.ndarray, length_km: float) -> LumpedSection:
    return LumpedSection(length_km=length_km,
                         r_ohm=phase_matrix(r[0], r[1]) * length_km,
                         l_h=phase_matrix(l[0], l[1]) * length_km,
                         c_half_f=phase_matrix(c[0], c[1]) * length_km / 2.0)


@numba.njit(cache=True, inline="always")
def bergeron_history_at(buf: np.ndarray, sec: int, s0: int, s1: int, end: int, mode: int, frac: float,
                        h: float) -> float:
    """bergeron_history of section `sec` of a stack of rings buf[sec, end, mode, slot], with the
    slots of t - τ rounded down (s0) and one step earlier (s1) given."""
    other = 1 - end
    a_far = (1.0 - frac) * buf[sec, other, mode, s0] + frac * buf[sec, other, mode, s1]
    a_near = (1.0 - frac) * buf[sec, end, mode, s0] + frac * buf[sec, end, mode, s1]
    return -0.5 * (1.0 + h) * a_far - 0.5 * (1.0 - h) * a_near


@numba.njit(cache=True, inline="always")
def bergeron_history(buf: np.ndarray, step: int, nb: int, end: int, mode: int,
                     delay_steps: int, frac: float, h: float) -> float:
    """Modal history source I_k(t - τ) at `end` for the step counter `step` (buf[end, mode, slot])."""
    return bergeron_history_at(buf.reshape((1,) + buf.shape), 0, (step - delay_steps) % nb,
                               (step - delay_steps - 1) % nb, end, mode, frac, h)


@numba.njit(cache=True, inline="always")
def bergeron_store_at(buf: np.ndarray, sec: int, slot: int, end: int, mode: int,
                      v_mode: float, i_mode: float, z_inv: float, h: float) -> None:
    """bergeron_store into section `sec` of a stack of rings, with the ring slot of this step given."""
    buf[sec, end, mode, slot] = v_mode * z_inv + h * i_mode


@numba.njit(cache=True, inline="always")
def bergeron_store(buf: np.ndarray, step: int, nb: int, end: int, mode: int,
                   v_mode: float, i_mode: float, z_inv: float, h: float) -> None:
    """Store a_k = v/Z + h·i of this step, the quantity both ends read τ later."""
    bergeron_store_at(buf.reshape((1,) + buf.shape), 0, step % nb, end, mode, v_mode, i_mode, z_inv, h)
