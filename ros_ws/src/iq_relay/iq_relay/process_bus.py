"""An IEC 61850-9-2 Sampled Values stream turned into the relays' sample batches (the IED's process-bus input).

`SvAssembler` takes the ASDUs of one selected stream in arrival order (decoded
by `iq_common.iec61850.sv`, from a real merging unit, a test set or the lab's
own publisher) and gives `SampleBatch`es for the relay channel. What it does
with each kind of trouble, so that the stream guard in front of every element
(iq_relay.guard) sees it and the relay reports it:

- **the counter.** smpCnt wraps at the stream's rate (once a second). The
  assembler numbers samples on one counter that does not wrap: the first ASDU
  is placed on the clock (with smpSynch, smpCnt 0 is the top of a second, so
  the sample of smpCnt c received at time t belongs to the second that puts
  it nearest to t), and each next one by its step from the last, modulo
  the rate. With the run's epoch given (a whole second, as the lab's is), the
  counter is the plant's own sample number, so trips are judged on the same
  samples as over ROS.
- **a gap** (samples missing): the batch in progress ends, and the next one
  starts after the gap; the guard sees the jump in first_sample and blocks the
  element until its memory has refilled.
- **a duplicate or a sample from the past** (a repeated frame, a reordering
  by less than a quarter of the wrap): dropped and counted, never fed twice.
- **a jump of a quarter of the wrap or more backwards, or a silence of half a
  wrap or more**: the counter is placed on the clock again (a restarted
  merging unit), which the guard sees as a gap.
- **confRev or svID changes, smpSynch**: a new batch starts; the guard blocks
  on the changed conf_rev.
- **quality**: per batch the validity is the worst of its samples (invalid over
  questionable over good) and the detail bits are OR-ed; a change of quality
  ends a batch, so good samples are not marked bad. The 9-2 simulate bit (and
  each channel's test bit) sets the batch's test flag: its decisions never
  reach a live breaker.

No ROS import: the subscriber node, the pcap replay and the tests share it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from iq_common.iec61850.sv import SvFrame, from_counts
from iq_relay.stream import SampleBatch

__all__ = ["SvAssembler", "combine_quality", "AssemblerStats"]

_VALIDITY_MASK, _INVALID, _QUESTIONABLE, _TEST = 0b11, 0b01, 0b11, 1 << 11
_BACKWARD_FRACTION = 0.25  # a step back by less than this share of the wrap is a late or repeated sample
_SILENCE_FRACTION = 0.5  # a silence this long (of the wrap) makes the step modulo the rate ambiguous


def combine_quality(words: np.ndarray) -> int:
    """One quality word for a set of IEC 61850-7-3 quality words: the worst validity, the detail bits OR-ed."""
    w = np.asarray(words, dtype=np.uint32).ravel()
    if w.size == 0:
        return 0
    validity = w & _VALIDITY_MASK
    worst = _INVALID if (validity == _INVALID).any() else (_QUESTIONABLE if (validity == _QUESTIONABLE).any() else 0)
    details = int(np.bitwise_or.reduce(w & ~np.uint32(_VALIDITY_MASK)))
    return details | worst


@dataclass
class AssemblerStats:
    asdus: int = 0
    duplicates: int = 0  # repeated or late samples, dropped
    gaps: int = 0  # jumps forward of the counter
    missing_samples: int = 0  # samples the gaps skipped
    realigned: int = 0  # the counter placed on the clock again (restart or long silence)
    conf_rev_changes: int = 0
    notes: list[str] = field(default_factory=list)  # one line per event, for the node's diagnostics


@dataclass
class _Open:
    first: int
    sv_id: str
    conf_rev: int
    quality: int
    stamp_ns: int
    values: list[np.ndarray] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.values)


class SvAssembler:
    """The ASDUs of one stream, in arrival order -> SampleBatches of `batch_samples` (or fewer at a break)."""

    def __init__(self, sample_rate_hz: float, batch_samples: int, *, epoch_ns: int = 0, run_id: str = "",
                 wrap: int | None = None) -> None:
        if not (sample_rate_hz > 0 and np.isfinite(sample_rate_hz)):
            raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz}")
        if batch_samples < 1:
            raise ValueError(f"batch_samples must be >= 1, got {batch_samples}")
        self.rate = float(sample_rate_hz)
        self.wrap = int(wrap if wrap is not None else round(sample_rate_hz))  # smpCnt counts 0 .. wrap-1
        if self.wrap < 2:
            raise ValueError(f"the smpCnt wrap must be >= 2, got {self.wrap}")
        self.batch_samples = int(batch_samples)
        self.epoch_ns = int(epoch_ns)
        self.run_id = run_id
        self.stats = AssemblerStats()
        self._last: tuple[int, int, int] | None = None  # (counter, smpCnt, arrival ns) of the last sample taken
        self._open: _Open | None = None

    # --- the counter -------------------------------------------------------------------------------------------
    def _on_clock(self, smp_cnt: int, now_ns: int) -> int:
        """The counter of smpCnt received at now_ns: the wrap period that puts the sample nearest to now (the
        transfer delay and a clock a few ms behind, as a node on /clock is, are far below half a wrap)."""
        period_s = self.wrap / self.rate
        since_epoch_s = (now_ns - self.epoch_ns) / 1e9
        period = round((since_epoch_s - smp_cnt / self.rate) / period_s)
        return period * self.wrap + smp_cnt

    def _placed(self, smp_cnt: int, now_ns: int) -> int | None:
        counter = self._on_clock(smp_cnt, now_ns)
        if counter < 0:
            self.stats.notes.append(f"smpCnt {smp_cnt} at {now_ns} ns lies before the epoch {self.epoch_ns} ns: dropped")
            return None
        return counter

    def _counter(self, smp_cnt: int, now_ns: int) -> int | None:
        """The sample's counter, or None for a duplicate or late sample (dropped)."""
        if self._last is None:
            return self._placed(smp_cnt, now_ns)
        last_counter, last_cnt, last_ns = self._last
        if now_ns - last_ns >= _SILENCE_FRACTION * self.wrap / self.rate * 1e9:
            self.stats.realigned += 1
            self.stats.notes.append(f"silence of {(now_ns - last_ns) / 1e9:.3f} s: smpCnt {smp_cnt} placed on the clock")
            return self._placed(smp_cnt, now_ns)
        step = (smp_cnt - last_cnt) % self.wrap
        if step == 0 or step > self.wrap * (1.0 - _BACKWARD_FRACTION):
            back = 0 if step == 0 else self.wrap - step
            if step == 0 or back < self.wrap * _BACKWARD_FRACTION:
                self.stats.duplicates += 1
                self.stats.notes.append(f"smpCnt {smp_cnt} after {last_cnt}: " +
                                        ("a duplicate" if step == 0 else f"{back} samples late") + ", dropped")
                return None
        return last_counter + step

    # --- batches -----------------------------------------------------------------------------------------------
    def feed(self, *, sv_id: str, smp_cnt: Iterable[int], conf_rev: int, values: np.ndarray, quality: np.ndarray,
             simulation: bool, now_ns: int) -> list[SampleBatch]:
        """One frame's ASDUs (smp_cnt (k,), values (k, 8) counts, quality (k, 8)); the batches it completes."""
        out: list[SampleBatch] = []
        values = np.asarray(values)
        quality = np.asarray(quality, dtype=np.uint32)
        for j, cnt in enumerate(smp_cnt):
            cnt = int(cnt)
            if not 0 <= cnt < self.wrap:
                self.stats.notes.append(f"smpCnt {cnt} outside 0..{self.wrap - 1}: dropped")
                continue
            self.stats.asdus += 1
            counter = self._counter(cnt, now_ns)
            if counter is None:
                continue
            words = quality[j]
            q = (combine_quality(words) if words.any() else 0) | (_TEST if simulation else 0)
            o = self._open
            expected = o.first + o.n if o is not None else (self._last[0] + 1 if self._last is not None else counter)
            if counter != expected:
                self.stats.gaps += 1
                self.stats.missing_samples += max(counter - expected, 0)
                self.stats.notes.append(f"smpCnt gap: {counter - expected} samples missing before smpCnt {cnt}")
            if o is not None and (counter != expected or sv_id != o.sv_id or conf_rev != o.conf_rev or q != o.quality):
                if conf_rev != o.conf_rev:
                    self.stats.conf_rev_changes += 1
                    self.stats.notes.append(f"confRev {o.conf_rev} -> {conf_rev}")
                out.append(self._close())
                o = None
            if o is None:
                stamp = self.epoch_ns + round(counter * 1e9 / self.rate)
                o = self._open = _Open(counter, sv_id, int(conf_rev), q, stamp)
            o.values.append(values[j])
            self._last = (counter, cnt, now_ns)
            if o.n >= self.batch_samples:
                out.append(self._close())
        return out

    def feed_frame(self, frame: SvFrame, now_ns: int) -> list[SampleBatch]:
        """A decoded frame's ASDUs, in order, received at now_ns; the batches they complete."""
        out: list[SampleBatch] = []
        for a in frame.asdus:
            out += self.feed(sv_id=a.sv_id, smp_cnt=[a.smp_cnt], conf_rev=a.conf_rev, values=a.values[None, :],
                             quality=a.quality[None, :], simulation=frame.simulation, now_ns=now_ns)
        return out

    def flush(self) -> list[SampleBatch]:
        """The batch in progress, if any (the stream paused, or ended)."""
        return [self._close()] if self._open is not None else []

    @property
    def pending(self) -> int:
        return self._open.n if self._open is not None else 0

    def _close(self) -> SampleBatch:
        o = self._open
        assert o is not None
        self._open = None
        v, i = from_counts(np.stack(o.values))  # 9-2LE scaling: 1 mA, 10 mV
        return SampleBatch(o.sv_id, o.conf_rev, o.first, self.rate, o.stamp_ns, o.quality, v, i, run_id=self.run_id)
