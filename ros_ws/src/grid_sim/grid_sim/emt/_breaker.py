"""Bus-1 circuit breaker: ideal poles that open at their own current zero after the operating time.

A pole is a two-valued resistance. Closed it is 0.1 mΩ (1e-5 of the source
impedance, a negligible drop); open it is 1 GΩ (a 0.2 mA residual at 220 kV).
Both keep the nodal matrix regular without changing its size, so every
topology's inverse can be computed once.
"""

from __future__ import annotations

import numba

__all__ = ["R_CLOSED_OHM", "R_OPEN_OHM", "NEVER", "interrupts"]

R_CLOSED_OHM = 1e-4
R_OPEN_OHM = 1e9
NEVER = 2**62  # step index of a command that was not given


@numba.njit(cache=True, inline="always")
def interrupts(armed: bool, i_now: float, i_prev: float) -> bool:
    """An armed pole interrupts at the step where its current has passed through zero.

    The arc is assumed to extinguish at the first natural zero; the current at that
    step is at most one step's worth of di/dt, so the chop is negligible.
    """
    return armed and i_now * i_prev <= 0.0
