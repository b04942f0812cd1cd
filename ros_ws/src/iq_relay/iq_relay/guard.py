"""Stream supervision in front of a relay element: what may reach the element, and when it is blind.

A protection element must never decide on data it cannot trust. `StreamGuard`
judges every batch before the element sees it:

- a gap, a repeat or a reordering of `first_sample`, NaN/Inf values, invalid or
  questionable quality, a changed sampling rate, sv_id or conf_rev: the batch
  is withheld, the element must be reset (its memory no longer describes one
  continuous signal) and the guard reports the element blocked, with the
  reason, until `rearm_samples` of good, continuous data have passed (the
  element's own memory, p cycles, is full again);
- test-flagged quality: the batch is processed, but whatever it decides is
  marked as test and never reaches a live breaker (IEC 61850-7-4 Beh/test);
- no batch for longer than `stall_timeout_s`: reported as a stall (the caller
  checks with `check_stall`); the element is blocked while it lasts. When the
  stream resumes without a gap in the counter, its memory still describes one
  continuous signal and the element goes on (what was queued is processed); a
  gap restarts it as any gap does. A timeout of 0 disables stall supervision,
  for streams not paced by a clock (replay or simulation as fast as possible);
- a message that cannot be read at all (`reject`): the element restarts on
  the next good batch.

No ROS import: the same guard runs in the nodes, in replay and in tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from iq_relay.stream import SampleBatch

__all__ = ["Verdict", "GuardDecision", "StreamGuard", "QUALITY_VALIDITY_MASK", "QUALITY_INVALID",
           "QUALITY_QUESTIONABLE", "QUALITY_TEST"]

# IEC 61850-7-3 quality word as carried in 9-2LE (the same constants as iq_msgs/SampledValues).
QUALITY_VALIDITY_MASK = 0b11
QUALITY_INVALID = 0b01
QUALITY_QUESTIONABLE = 0b11
QUALITY_TEST = 1 << 11


class Verdict(Enum):
    PROCESS = "process"  # feed the batch to the element
    RESET_AND_DROP = "reset_and_drop"  # reset the element, withhold this batch
    RESET_AND_PROCESS = "reset_and_process"  # reset the element, then feed this batch as a new start


@dataclass(frozen=True)
class GuardDecision:
    verdict: Verdict
    reason: str  # empty when the batch is good
    test: bool  # decisions on this batch are test decisions
    blocked: bool  # the element cannot be trusted yet (bad data seen, not yet re-armed)


@dataclass
class StreamGuard:
    """Judges batches of one sampled-value stream, in arrival order."""

    rearm_samples: int  # good samples after a fault before the element counts as armed again
    stall_timeout_s: float = 0.1

    def __post_init__(self) -> None:
        if self.rearm_samples < 1:
            raise ValueError(f"rearm_samples must be >= 1, got {self.rearm_samples}")
        if not (math.isfinite(self.stall_timeout_s) and self.stall_timeout_s >= 0):
            raise ValueError(f"stall_timeout_s must be >= 0 s (0: no stall supervision), got {self.stall_timeout_s}")
        self._expected: int | None = None
        self._rate: float | None = None
        self._sv_id: str | None = None
        self._conf_rev: int | None = None
        self._armed_from: int | None = None  # first sample at which the element is armed again
        self._reason = _NO_DATA
        self._last_arrival_s: float | None = None
        self._stalled = False
        self._restart = ""  # why the next good batch must restart the element

    @property
    def blocked_reason(self) -> str:
        return self._reason

    @property
    def stalled(self) -> bool:
        return self._stalled

    def judge(self, batch: SampleBatch, arrival_s: float) -> GuardDecision:
        """Judge the next batch; `arrival_s` is a monotonic clock reading (for stall detection)."""
        self._last_arrival_s = arrival_s
        test = bool(batch.quality & QUALITY_TEST)
        value_fault = self._value_fault(batch)
        if value_fault:
            # The values cannot be trusted; the samples are consumed all the same.
            self._block(value_fault, batch.end_sample)
            self._expected = batch.end_sample
            return GuardDecision(Verdict.RESET_AND_DROP, value_fault, test, True)
        if self._expected is not None and batch.first_sample < self._expected:
            # Samples the element already has: never feed them twice, and the stream
            # that produced them is suspect, so the element starts over.
            reason = (f"repeated or out-of-order batch: first_sample {batch.first_sample}, "
                      f"expected {self._expected}")
            self._block(reason, self._expected)
            return GuardDecision(Verdict.RESET_AND_DROP, reason, test, True)
        restart = self._discontinuity(batch) or self._restart
        self._restart, self._stalled = "", False
        self._expected = batch.end_sample
        self._rate, self._sv_id, self._conf_rev = batch.sample_rate_hz, batch.sv_id, batch.conf_rev
        if restart:
            # Good values after a discontinuity: they start the element's new memory.
            self._block(restart, batch.first_sample)
            return GuardDecision(Verdict.RESET_AND_PROCESS, restart, test, True)
        if self._armed_from is None and self._reason == _NO_DATA:
            self._block("filling the element's memory", batch.first_sample)
        blocked = self._armed_from is not None and batch.end_sample < self._armed_from
        if self._armed_from is not None and not blocked:
            self._armed_from, self._reason = None, ""
        return GuardDecision(Verdict.PROCESS, self._reason if blocked else "", test, blocked)

    def check_stall(self, now_s: float) -> str | None:
        """The stall reason once no batch arrived for stall_timeout_s (reported once per stall)."""
        if self._last_arrival_s is None or self._stalled or self.stall_timeout_s == 0:
            return None
        if now_s - self._last_arrival_s > self.stall_timeout_s:
            self._stalled = True
            return f"stream stalled: no batch for more than {self.stall_timeout_s * 1e3:.0f} ms"
        return None

    def reject(self, reason: str) -> None:
        """A message of the stream could not be read: block; the next good batch restarts the element."""
        self._block(reason, self._expected or 0)
        self._restart = f"stream resumed after an unreadable message ({reason})"

    def _block(self, reason: str, from_sample: int) -> None:
        self._reason = reason
        self._armed_from = from_sample + self.rearm_samples

    @staticmethod
    def _value_fault(b: SampleBatch) -> str:
        if not (np.isfinite(b.v).all() and np.isfinite(b.i).all()):
            return "non-finite sample values (NaN or Inf)"
        validity = b.quality & QUALITY_VALIDITY_MASK
        if validity == QUALITY_INVALID:
            return "quality invalid"
        if validity == QUALITY_QUESTIONABLE:
            return "quality questionable"
        return ""

    def _discontinuity(self, b: SampleBatch) -> str:
        if self._expected is None:
            return ""
        if b.sv_id != self._sv_id:
            return f"stream changed: sv_id {self._sv_id!r} -> {b.sv_id!r}"
        if b.conf_rev != self._conf_rev:
            return f"stream reconfigured: conf_rev {self._conf_rev} -> {b.conf_rev}"
        if b.sample_rate_hz != self._rate:
            return f"sampling rate changed: {self._rate} Hz -> {b.sample_rate_hz} Hz"
        if b.first_sample > self._expected:
            return f"gap: samples {self._expected}..{b.first_sample - 1} missing"
        return ""


_NO_DATA = "no data yet"
