"""Trip events: the edges of the per-loop operate signals, shared by the elements."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ._frontend import LOOPS

__all__ = ["TripEvent", "edge_events", "has_edges"]

_LONG_BATCH = 64  # samples: beyond, the rows that change are found with numpy first


@dataclass(frozen=True)
class TripEvent:
    element: str  # "td21.zone1", "quad.zone1", "quad.zone2"
    sample: int  # deciding sample, counted from construction / reset of the element
    time_s: float  # sample / fs
    loops: tuple[str, ...]  # loops that operated (operate) or dropped out (reset)
    operate: bool  # True: trip; False: reset of a trip
    criterion: str | None = None  # td21: "time" or "threshold"
    time_from_disturbance_s: float | None = None  # td21: from the detector's pickup


def edge_events(element: str, operated: np.ndarray, previous: np.ndarray, sample_start: int,
                fs_hz: float, criterion: str | None = None,
                disturbance_sample: int = -1) -> list[TripEvent]:
    """Events at the rising (operate) and falling (reset) edges of `operated` (n, 6)."""
    # Plain lists: a batch holds a few samples, for which numpy's per-call cost dominates (this runs
    # on the batch that decides a trip, in front of its publication). A long batch (an offline run feeds
    # a whole record at once) visits only the rows that differ from the one before.
    last = previous.tolist()
    events: list[TripEvent] = []
    if operated.shape[0] > _LONG_BATCH:
        before = np.concatenate([np.asarray(previous, dtype=operated.dtype)[None, :], operated[:-1]])
        rows = [(int(k), operated[k].tolist()) for k in np.flatnonzero((operated != before).any(axis=1))]
    else:
        rows = list(enumerate(operated.tolist()))
    for k, row in rows:
        if row != last:
            sample = sample_start + k
            since = (sample - disturbance_sample) / fs_hz if disturbance_sample >= 0 else None
            for operate in (True, False):
                loops = tuple(LOOPS[j] for j in range(len(row)) if row[j] != last[j] and row[j] == operate)
                if loops:
                    events.append(TripEvent(element, sample, sample / fs_hz, loops, operate, criterion, since))
            last = row
    return events


@numba.njit(cache=True)
def has_edges(operated, before):
    """Any change of the (signals, n, 6) operate arrays from `before` (signals, 6) or between samples."""
    n_signals, n_rows, n_loops = operated.shape
    for s in range(n_signals):
        for j in range(n_loops):
            last = before[s, j]
            for k in range(n_rows):
                if operated[s, k, j] != last:
                    return True
                last = operated[s, k, j]
    return False
