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

__all__ = ["steps_per_sample", "anti_alias_fir", "kaiser_lowpass"]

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


def kaiser_lowpass(stopband_db: float, width: float, cutoff: float) -> np.ndarray:
    """Kaiser's window design of a low-pass FIR (Kaiser 1974; Oppenheim & Schafer, Discrete-Time Signal
    Processing, §7.6): `width` the transition band and `cutoff` the −6 dB edge, both as fractions of the
    Nyquist frequency; odd length, unit DC gain. The same filter as scipy.signal's kaiserord and firwin
    (tests/test_emt_simulate.py), without importing scipy.signal (half a second at every start)."""
    a = stopband_db
    beta = 0.1102 * (a - 8.7) if a > 50.0 else (0.5842 * (a - 21.0) ** 0.4 + 0.07886 * (a - 21.0) if a > 21.0 else 0.0)
    numtaps = int(math.ceil((a - 7.95) / (2.285 * math.pi * width) + 1.0)) | 1
    m = np.arange(numtaps) - 0.5 * (numtaps - 1)
    taps = cutoff * np.sinc(cutoff * m) * np.kaiser(numtaps, beta)
    return taps / taps.sum()


# Designed once per rate.
@functools.lru_cache(maxsize=16)
def _anti_alias_fir(sample_rate_hz: float, steps: int) -> np.ndarray:
    f_internal = sample_rate_hz * steps
    if steps == 1:
        return np.ones(1)
    width = (_STOP_FRACTION - _PASS_FRACTION) * sample_rate_hz / (0.5 * f_internal)
    cutoff = 0.5 * (_PASS_FRACTION + _STOP_FRACTION) * sample_rate_hz / (0.5 * f_internal)
    return kaiser_lowpass(_STOPBAND_DB, width, cutoff)
