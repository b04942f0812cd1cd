"""Sampled-value batches as the relays see them, and their validation.

A `SampledValues` message (or its CDR bytes) becomes a `SampleBatch` of numpy
arrays only after its structure is checked; a malformed message raises `StreamError` naming
the stream, the batch and what is wrong. No rclpy import: the message is
read by attribute, so recorded messages decode to the same batches.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np

from iq_common import sv_cdr
from iq_common.errors import LabError
from iq_common.timebase import join_ns, split_ns

__all__ = ["StreamError", "SampleBatch", "batch_from_msg", "batch_from_cdr", "batch_to_cdr", "PHASE_FIELDS"]

PHASE_FIELDS = sv_cdr.PHASES  # va, vb, vc, ia, ib, ic


class StreamError(LabError, ValueError):
    """A sampled-value batch that cannot be used as it is."""


@dataclass(frozen=True)
class SampleBatch:
    sv_id: str
    conf_rev: int
    first_sample: int
    sample_rate_hz: float
    stamp_ns: int  # time of the first sample
    quality: int
    v: np.ndarray  # (n, 3) phase-to-ground voltages, V
    i: np.ndarray  # (n, 3) phase currents, A
    run_id: str = ""  # the run the stream belongs to (iq_common.runs)

    @property
    def n(self) -> int:
        return int(self.v.shape[0])

    @property
    def end_sample(self) -> int:
        """Counter of the sample after the last one of this batch."""
        return self.first_sample + self.n


def _as_float64(values: Any) -> np.ndarray:
    if isinstance(values, array) and values.typecode == "d":
        return np.frombuffer(values, dtype=np.float64)
    return np.asarray(values, dtype=np.float64)


def batch_from_msg(msg: Any) -> SampleBatch:
    """Check a SampledValues message's structure and return its samples as arrays.

    Raises StreamError for unequal or empty arrays or a sampling rate that is
    not a positive finite number. The values themselves (NaN, quality) are
    judged by the relay's stream supervision, which blocks rather than raises.
    """
    lengths = tuple(len(getattr(msg, name)) for name in PHASE_FIELDS)
    rate = float(msg.sample_rate_hz)
    _check(str(msg.sv_id), int(msg.first_sample), lengths, rate)
    # One (n, 6) block, filled column by column: rclpy hands float64[] fields over as
    # array('d'), which numpy reads without a copy through the buffer protocol.
    block = np.empty((lengths[0], 6))
    for k, name in enumerate(PHASE_FIELDS):
        block[:, k] = _as_float64(getattr(msg, name))
    return SampleBatch(sv_id=str(msg.sv_id), conf_rev=int(msg.conf_rev), first_sample=int(msg.first_sample),
                       sample_rate_hz=rate, stamp_ns=join_ns(msg.header.stamp.sec, msg.header.stamp.nanosec),
                       quality=int(msg.quality), v=block[:, :3], i=block[:, 3:], run_id=str(getattr(msg, "run_id", "")))


def batch_from_cdr(data: bytes | memoryview) -> SampleBatch:
    """The same as `batch_from_msg`, from the message's serialised bytes (a raw subscription, a bag).

    Bytes that are not a SampledValues at all raise StreamError too, with the parser's reason.
    """
    try:
        f = sv_cdr.decode(data)
    except sv_cdr.CdrError as exc:
        raise StreamError(f"unreadable SampledValues ({len(data)} bytes): {exc}") from None
    _check(f.sv_id, f.first_sample, f.lengths, f.sample_rate_hz)
    return SampleBatch(sv_id=f.sv_id, conf_rev=f.conf_rev, first_sample=f.first_sample,
                       sample_rate_hz=f.sample_rate_hz, stamp_ns=join_ns(f.stamp_sec, f.stamp_nanosec),
                       quality=f.quality, v=f.samples[:, :3], i=f.samples[:, 3:], run_id=f.run_id)


def _check(sv_id: str, first_sample: int, lengths: tuple[int, ...], rate: float) -> None:
    where = f"SampledValues sv_id={sv_id!r} first_sample={first_sample}"
    if len(set(lengths)) != 1:
        detail = ", ".join(f"{name} {n}" for name, n in zip(PHASE_FIELDS, lengths))
        raise StreamError(f"{where}: arrays differ in length ({detail}); every array must hold one entry per sample")
    if lengths[0] == 0:
        raise StreamError(f"{where}: the batch holds no samples")
    if not (np.isfinite(rate) and rate > 0.0):
        raise StreamError(f"{where}: sample_rate_hz must be a positive finite number, got {rate!r}")


def batch_to_cdr(batch: SampleBatch, *, frame_id: str = "bus1", smp_synch: int = 0, sv_id: str | None = None) -> bytes:
    """The serialised SampledValues of a batch (the inverse of `batch_from_cdr`); sv_id, if given, replaces
    the batch's (a foreign record published under its own name)."""
    sec, nanosec = split_ns(batch.stamp_ns)
    return sv_cdr.encode(stamp_sec=sec, stamp_nanosec=nanosec, frame_id=frame_id,
                         sv_id=batch.sv_id if sv_id is None else sv_id, conf_rev=batch.conf_rev,
                         first_sample=batch.first_sample, sample_rate_hz=batch.sample_rate_hz, smp_synch=smp_synch,
                         quality=batch.quality, v=batch.v, i=batch.i, run_id=batch.run_id)
