"""The lab's merging unit: the simulator's sample stream as IEC 61850-9-2 frames with their departure times.

`MergingUnit` turns batches of the stream (primary V and A, a quality word, the test flag) into SV
frames of its profile (9-2LE: one ASDU a frame; IEC 61869-9: two) and gives each frame the wall-clock
instant at which it is due. The node (grid_sim.sv_publisher) sends them then.

- Values: `iq_common.iec61850.sv.to_counts` (1 mA, 10 mV, IN and UN the sums); a value beyond INT32 is
  saturated and its channel's quality gets the overflow bit and questionable validity (IEC 61850-7-3:
  overflow is a detail of a questionable value).
- Quality: the stream's quality word goes to all eight channels; its test bit also sets the frame's
  simulate bit (Ed. 2, Reserved1 bit 15): test data is marked the way a test set marks it.
- smpCnt is the stream's sample counter modulo the wrap (the rate: once a second). The lab's epoch is a
  whole second, so smpCnt 0 falls on the top of each second of the stream's time, as smpSynch asks.
- Departure: a merging unit sends each sample as it is taken. The stream reaches this process in batches,
  so frames are held back by `delay_s` and then leave at the stream's own pace: the frame whose last
  sample is k is due at anchor + (k + 1)/fs, the anchor set by the first batch (its arrival on the
  monotonic clock, less its stream time, plus the delay). A batch later than the delay makes its frames
  late (sent at once, counted); it never shifts the pace.
- Chunk invariant: samples left over when a batch does not fill the last frame wait for the next batch.

No ROS import.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from iq_common.iec61850 import sv

__all__ = ["MergingUnit", "DueFrame"]

_TEST = 1 << 11
_QUESTIONABLE, _OVERFLOW = 0b11, 1 << 2


@dataclass(frozen=True)
class DueFrame:
    due_ns: int  # on time.monotonic_ns()
    frame: bytes
    last_sample: int


@dataclass
class MergingUnit:
    encoder: sv.SvEncoder
    sample_rate_hz: float
    delay_s: float = 0.004
    late_frames: int = 0
    _anchor_ns: int | None = None
    _pending: list[tuple[int, np.ndarray, np.ndarray, bool]] = field(default_factory=list)  # sample, counts, q, test
    _next_sample: int | None = None

    def __post_init__(self) -> None:
        cfg = self.encoder.cfg
        self.asdus = int(cfg.asdus_per_frame)
        assert cfg.smp_rate is not None  # SvConfig sets it to the profile's rate when not given
        self.wrap = int(cfg.smp_rate)
        if float(cfg.rate_hz) != float(self.sample_rate_hz):
            raise ValueError(f"the stream is sampled at {self.sample_rate_hz:g} Hz; profile {cfg.profile} at "
                             f"{cfg.f_hz:g} Hz needs {cfg.rate_hz} Hz (set the simulator's sample_rate_hz to it)")
        if not self.delay_s >= 0.0:
            raise ValueError(f"delay_s must be >= 0, got {self.delay_s}")

    def frames(self, first_sample: int, v: np.ndarray, i: np.ndarray, quality: int, now_ns: int) -> list[DueFrame]:
        """The frames a batch completes (first_sample its stream counter, v/i (n, 3) primary V/A)."""
        n = int(np.asarray(v).shape[0])
        if n == 0:
            return []
        if self._anchor_ns is None:
            self._anchor_ns = now_ns - round(first_sample * 1e9 / self.sample_rate_hz) + round(self.delay_s * 1e9)
        if self._next_sample is not None and first_sample != self._next_sample:
            self._pending.clear()  # a gap: the frame in progress cannot be completed with the next samples
        values, overflow = sv.to_counts(np.asarray(v, dtype=np.float64), np.asarray(i, dtype=np.float64))
        q = np.full(values.shape, np.uint32(quality), dtype=np.uint32)
        q[overflow] = (q[overflow] & ~np.uint32(0b11)) | np.uint32(_QUESTIONABLE | _OVERFLOW)
        test = bool(quality & _TEST)
        for j in range(n):
            self._pending.append((first_sample + j, values[j], q[j], test))
        self._next_sample = first_sample + n
        out: list[DueFrame] = []
        while len(self._pending) >= self.asdus:
            take, self._pending = self._pending[:self.asdus], self._pending[self.asdus:]
            first = take[0][0]
            last = take[-1][0]
            frame = self.encoder.encode(first % self.wrap, np.stack([t[1] for t in take]),
                                        np.stack([t[2] for t in take]), any(t[3] for t in take))
            due = self._anchor_ns + round((last + 1) * 1e9 / self.sample_rate_hz)
            if due < now_ns:
                self.late_frames += 1
            out.append(DueFrame(due, frame, last))
        return out
