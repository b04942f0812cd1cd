"""Anti-alias filtering and decimation from the internal step to the relay sample rate.

The internal step is chosen as a whole fraction of the output sample period, so
every preset (4000, 4800, 5000 Hz) decimates by an integer factor and no
resampling is needed. The anti-alias filter is a linear-phase (symmetric) FIR;
the simulator runs its half-length ahead of the output, so the output at t_s is
the band-limited waveform at exactly t_s (no filter delay in what the relay sees).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import signal

__all__ = ["steps_per_sample", "anti_alias_fir"]

# Flat to 0.3 fs (1.5 kHz at 5 kHz: everything the relays' 450 Hz filters pass is untouched)
# and ≥ 60 dB down from the output Nyquist frequency on (aliases below the 12-bit level).
_PASS_FRACTION = 0.3
_STOP_FRACTION = 0.5
_STOPBAND_DB = 60.0


def steps_per_sample(sample_rate_hz: float, dt_max_s: float) -> int:
    """Smallest whole number of internal steps per output sample with a step ≤ dt_max_s."""
    return max(1, math.ceil(1.0 / (sample_rate_hz * dt_max_s) - 1e-9))


def anti_alias_fir(sample_rate_hz: float, steps: int) -> np.ndarray:
    """Kaiser-window low-pass at the internal rate, odd length, unit DC gain."""
    return _anti_alias_fir(float(sample_rate_hz), int(steps)).copy()


# Designed once per rate: the design (kaiserord, firwin) costs more than a simulation's set-up.
@functools.lru_cache(maxsize=16)
def _anti_alias_fir(sample_rate_hz: float, steps: int) -> np.ndarray:
    f_internal = sample_rate_hz * steps
    if steps == 1:
        return np.ones(1)
    width = (_STOP_FRACTION - _PASS_FRACTION) * sample_rate_hz / (0.5 * f_internal)
    numtaps, beta = signal.kaiserord(_STOPBAND_DB, width)
    numtaps |= 1
    cutoff = 0.5 * (_PASS_FRACTION + _STOP_FRACTION) * sample_rate_hz
    taps = signal.firwin(numtaps, cutoff, window=("kaiser", beta), fs=f_internal)
    return taps / taps.sum()
