"""A record as a relay stream: channel map, and SampleBatch objects like a merging unit's.

    cmap = parse_channel_map("va=SBUS A V-node,vb=SBUS B V-node,vc=SBUS C V-node,"
                             "ia=SBUS A 25 A I-branch,ib=SBUS B 25 B I-branch,ic=SBUS C 25 C I-branch")
    for batch in comtrade_batches("fault.cfg", cmap, target_fs_hz=4800.0, batch_size=5):
        channel.feed(batch)
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from iq_relay.stream import PHASE_FIELDS, SampleBatch

from ._errors import ComtradeError, TruncatedComtradeError
from ._reader import Record, read_comtrade, resample

__all__ = ["ChannelMap", "parse_channel_map", "record_batches", "comtrade_batches", "COMTRADE_SV_ID"]

COMTRADE_SV_ID = "COMTRADE"  # the sv_id of a stream made from a record (a record has no merging unit)
_SCALES = ("v_scale", "i_scale")


@dataclass(frozen=True)
class ChannelMap:
    """Which analog channel feeds each relay input, and the factors to V and A (e.g. 1000 for kV, kA)."""

    va: str
    vb: str
    vc: str
    ia: str
    ib: str
    ic: str
    v_scale: float = 1.0
    i_scale: float = 1.0

    def columns(self, record: Record) -> tuple[np.ndarray, np.ndarray]:
        """The mapped (n, 3) voltages (V) and currents (A) of a record."""
        index = [record.analog_index(getattr(self, name)) for name in PHASE_FIELDS]
        return record.analog[:, index[:3]] * self.v_scale, record.analog[:, index[3:]] * self.i_scale


def parse_channel_map(text: str) -> ChannelMap:
    """From "va=NAME,vb=NAME,...,ic=NAME[,v_scale=X][,i_scale=X]" (ch_id has no commas, clause 7.3)."""
    known = {f.name for f in fields(ChannelMap)}
    values: dict[str, str] = {}
    for item in filter(str.strip, text.split(",")):
        key, sep, value = item.partition("=")
        key = key.strip().lower()
        if not sep or key not in known:
            raise ComtradeError(f"channel map item {item.strip()!r}: expected KEY=VALUE with KEY one of "
                                f"{', '.join(sorted(known))}")
        if key in values:
            raise ComtradeError(f"channel map gives {key} twice")
        values[key] = value.strip()
    absent = [name for name in PHASE_FIELDS if not values.get(name)]
    if absent:
        raise ComtradeError(f"channel map lacks {', '.join(absent)}; every one of {', '.join(PHASE_FIELDS)} "
                            "needs a channel")
    mapped: dict[str, Any] = {name: values[name] for name in PHASE_FIELDS}
    for key in _SCALES:
        if key in values:
            try:
                mapped[key] = float(values[key])
            except ValueError:
                raise ComtradeError(f"channel map {key}={values[key]!r} is not a number") from None
    return ChannelMap(**mapped)


def record_batches(record: Record, channel_map: ChannelMap, batch_size: int, *,
                   sv_id: str = COMTRADE_SV_ID) -> Iterator[SampleBatch]:
    """Consecutive batches of batch_size samples (the last may be shorter), first_sample from 0.

    Stamps follow the lab's time base from the record's start time. Quality
    is good (0): the relay's stream guard judges missing (NaN) values itself.
    """
    if batch_size < 1:
        raise ComtradeError(f"batch_size must be >= 1, got {batch_size}")
    # Channels are looked up now, not at the first next(): a bad map fails where it is given.
    v, i = channel_map.columns(record)
    return (SampleBatch(sv_id=sv_id, conf_rev=1, first_sample=k, sample_rate_hz=record.sample_rate_hz,
                        stamp_ns=record.stamp_ns(k), quality=0, v=v[k:k + batch_size], i=i[k:k + batch_size])
            for k in range(0, record.n_samples, batch_size))


def comtrade_batches(cfg_path: str | os.PathLike[str], channel_map: ChannelMap, target_fs_hz: float,
                     batch_size: int, *,
                     on_damage: Callable[[TruncatedComtradeError], None] | None = None) -> Iterator[SampleBatch]:
    """Read, resample to target_fs_hz and batch a record (see read_comtrade for a cut .dat).

    The record's start time is the first batch's stamp_ns (read_comtrade(cfg_path).start_ns).
    """
    record = resample(read_comtrade(cfg_path, on_damage=on_damage), target_fs_hz)
    return record_batches(record, channel_map, batch_size)
