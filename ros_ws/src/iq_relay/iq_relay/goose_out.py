"""A relay's trips as the state of one GOOSE control block (IEC 61850-8-1), without the wire or ROS.

The data set of a relay's control block (iq_common.iec61850.trip_blocks): per element its general trip
and the phases it involves (BOOLEAN, as a PTRC's Tr / an Op data object gives them, IEC 61850-7-4), then
the relay's health (ENS Health: 1 Ok, 2 Warning, 3 Alarm). A trip event sets its element's
general and the phases of its loops (AG: A; BC: B and C); a reset clears them. The relay's health is
"warning" while its element is blocked by bad input, "alarm" when it has stopped reporting.

`GooseState` holds the values, stNum and sqNum and the retransmission schedule: a change of any value
increments stNum, sets sqNum to 0 and is sent at once; then the same state is repeated at the
schedule's growing intervals up to the heartbeat, sqNum counting the repeats (IEC 61850-8-1 §18.1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from iq_common.iec61850.goose import RetransmitSchedule
from iq_common.iec61850.trip_blocks import HEALTH_ALARM, HEALTH_OK, HEALTH_WARNING

__all__ = ["GooseState", "GooseSend", "loop_phases"]

_PHASES = ("A", "B", "C")
_ST_NUM_WRAP = 2**32  # stNum is INT32U; after 2^32 - 1 it goes on at 1 (0 means "not yet sent")


def loop_phases(loops: Sequence[str]) -> set[str]:
    """The phases a trip's loops involve: "AG" -> {A}, "BC" -> {B, C}."""
    return {ch for loop in loops for ch in loop if ch in _PHASES}


@dataclass(frozen=True)
class GooseSend:
    """One message to send: the state, its counters and its timeAllowedToLive."""

    st_num: int
    sq_num: int
    values: tuple
    tal_ms: float
    t_ns: int  # the time of the last state change (the GOOSE `t` field)


class GooseState:
    """The control block of one relay: its data set, counters and retransmission."""

    def __init__(self, elements: Sequence[str], schedule: RetransmitSchedule) -> None:
        if not elements:
            raise ValueError("a GOOSE data set needs at least one element")
        self.elements = tuple(elements)
        self._trip = {e: {"general": False, **{p: False for p in _PHASES}} for e in self.elements}
        self.health = HEALTH_OK
        self.schedule = schedule
        self.st_num = 0
        self.sq_num = 0
        self.t_ns = 0
        self.changes = 0

    def values(self) -> tuple:
        out: list[object] = []
        for e in self.elements:
            s = self._trip[e]
            out += [s["general"], s["A"], s["B"], s["C"]]
        return tuple(out) + (self.health,)

    def set_trip(self, element: str, operate: bool, loops: Sequence[str], now_ns: int) -> GooseSend | None:
        """A trip (operate) or reset event of `element`: the message to send at once if the state changed."""
        if element not in self._trip:
            raise KeyError(f"element {element!r} is not in this data set ({', '.join(self.elements)})")
        s = self._trip[element]
        phases = loop_phases(loops) if operate else set()
        new = {"general": bool(operate), **{p: p in phases for p in _PHASES}}
        if operate:  # a second trip event while operated adds its phases; a reset clears them all
            new = {k: v or (s[k] if k != "general" else False) for k, v in new.items()}
        if new == s:
            return None
        self._trip[element] = new
        return self._changed(now_ns)

    def set_health(self, health: int, now_ns: int) -> GooseSend | None:
        if health not in (HEALTH_OK, HEALTH_WARNING, HEALTH_ALARM):
            raise ValueError(f"health must be 1, 2 or 3, got {health}")
        if health == self.health:
            return None
        self.health = health
        return self._changed(now_ns)

    def _changed(self, now_ns: int) -> GooseSend:
        self.st_num = self.st_num % (_ST_NUM_WRAP - 1) + 1
        self.sq_num = 0
        self.t_ns = now_ns
        self.changes += 1
        self.schedule.on_change(now_ns)
        return GooseSend(self.st_num, self.sq_num, self.values(), self.schedule.current_tal_ms, self.t_ns)

    def first(self, now_ns: int) -> GooseSend:
        """The first message of the control block (stNum 1): its initial state."""
        return self._changed(now_ns)

    def repeat_if_due(self, now_ns: int) -> GooseSend | None:
        """The retransmission due at now_ns, if any (sqNum + 1; it wraps to 1, 0 marks a new state)."""
        if self.st_num == 0 or not self.schedule.due(now_ns):
            return None
        self.sq_num = self.sq_num % (_ST_NUM_WRAP - 1) + 1
        self.schedule.on_repeat(now_ns)
        return GooseSend(self.st_num, self.sq_num, self.values(), self.schedule.current_tal_ms, self.t_ns)
