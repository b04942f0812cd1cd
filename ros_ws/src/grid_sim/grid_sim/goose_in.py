"""GOOSE trips into the simulated breaker (IEC 61850-8-1 subscriber side), without the wire or ROS.

The breaker's allowlist is the ROS path's (grid_sim node: `trip_relays`, `trip_elements`), carried to the
wire as one subscription per relay: its control block reference (gocbRef), APPID, data set reference and
the data set's entries (iq_relay.goose_out.data_set_names). A message opens the breaker only when all of
these hold, and otherwise it is ignored with its reason (counted, and said once per reason):

- it is of a subscribed control block (gocbRef and APPID both match) with the configured data set, confRev
  and number of entries (a data set not configured is never read: its entries could mean anything);
- its test (simulation) flag is clear: a test message never reaches a live breaker (IEC 61850-7-4 Beh);
- it is alive: the first message of a state (sqNum 0) from a publisher whose clock is synchronised (its
  `t`'s time quality says so) arrives within its timeAllowedToLive of the state's time `t`, give or take
  the clocks' skew (one held back or replayed later is stale; a repeat is later than `t` by design; an
  unsynchronised `t` says nothing), and a TAL of 0 is never alive;
- its stNum is new (greater than the last accepted one, modulo the wrap) or it repeats the last state
  (same stNum, greater sqNum); an older stNum, or the same stNum and sqNum again, is a duplicate or a
  message out of order;
- and an accepted element's `general` entry is TRUE.

No ROS import: the grid_sim node and the tests use it; `GooseInput` reads it from a raw link.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from iq_common.iec61850.goose import CLOCK_NOT_SYNCHRONIZED

__all__ = ["GooseSubscription", "GooseVerdict", "GooseTripListener", "GooseInput"]

_ST_NUM_HALF = 2**31  # stNum INT32U: "newer" is ahead by less than half the range


@dataclass(frozen=True)
class GooseSubscription:
    relay_id: str
    gocb_ref: str
    app_id: int
    dat_set: str
    entries: tuple[str, ...]  # the data set's entry names, in order
    conf_rev: int = 1


@dataclass(frozen=True)
class GooseVerdict:
    trip: bool
    relay_id: str
    reason: str  # why the message was ignored ("" when it was accepted)
    elements: tuple[str, ...] = ()  # the accepted elements whose general entry is TRUE


@dataclass
class _Last:
    st_num: int
    sq_num: int


@dataclass
class GooseTripListener:
    subscriptions: Sequence[GooseSubscription]
    trip_elements: Sequence[str] = ("td21.zone1", "quad.zone1")
    # How far the publisher's clock may be from this one (t is on the publisher's): the lab's nodes share the
    # plant's /clock, which a node hears up to a few batches late on a loaded machine (36 ms measured with
    # ten processes on two cores); a replayed or held-back message is older by seconds.
    clock_skew_ms: float = 100.0
    ignored: dict[str, int] = field(default_factory=dict)  # reason kind -> count

    def __post_init__(self) -> None:
        self._by_ref = {(s.gocb_ref, s.app_id): s for s in self.subscriptions}
        self._last: dict[tuple[str, int], _Last] = {}

    def _ignore(self, kind: str, relay_id: str, reason: str) -> GooseVerdict:
        self.ignored[kind] = self.ignored.get(kind, 0) + 1
        return GooseVerdict(False, relay_id, reason)

    def receive(self, msg: Any, now_ns: int) -> GooseVerdict:
        """One decoded GOOSE message (iq_common.iec61850.goose.GooseMessage) received at now_ns."""
        key = (msg.gocb_ref, msg.app_id)
        sub = self._by_ref.get(key)
        if sub is None:
            return self._ignore("not subscribed", "", f"gocbRef {msg.gocb_ref!r} APPID {msg.app_id:#06x} is not "
                                                       "an accepted relay's control block")
        if msg.dat_set != sub.dat_set or msg.conf_rev != sub.conf_rev or msg.num_entries != len(sub.entries) \
                or len(msg.values) != len(sub.entries):
            return self._ignore("data set", sub.relay_id,
                                f"data set {msg.dat_set!r} confRev {msg.conf_rev} with {len(msg.values)} entries is "
                                f"not the configured {sub.dat_set!r} confRev {sub.conf_rev} with {len(sub.entries)}")
        if msg.test:
            return self._ignore("test", sub.relay_id, "test (simulation) flag set: not for a live breaker")
        # t is the time of the state's change: a repeat (sqNum > 0) is later than it by design; the first
        # message of a state (sqNum 0) must arrive within its TAL of it, else it was held back or replayed.
        # t can be judged only when the publisher says its clock is synchronised (UtcTime quality, 8-1).
        synchronised = not msg.t_quality & CLOCK_NOT_SYNCHRONIZED
        if msg.tal_ms <= 0 or (synchronised and msg.sq_num == 0
                               and now_ns - msg.t_ns > (msg.tal_ms + self.clock_skew_ms) * 1e6):
            age_ms = (now_ns - msg.t_ns) / 1e6
            return self._ignore("expired", sub.relay_id,
                                f"timeAllowedToLive {msg.tal_ms:g} ms ran out: the state is {age_ms:.1f} ms old")
        last = self._last.get(key)
        if last is not None:
            ahead = (msg.st_num - last.st_num) % 2**32
            if ahead == 0 and msg.sq_num <= last.sq_num:
                return self._ignore("duplicate", sub.relay_id,
                                    f"stNum {msg.st_num} sqNum {msg.sq_num} again (last sqNum {last.sq_num})")
            if ahead >= _ST_NUM_HALF:
                return self._ignore("old stNum", sub.relay_id, f"stNum {msg.st_num} is older than {last.st_num}")
        self._last[key] = _Last(int(msg.st_num), int(msg.sq_num))
        values = dict(zip(sub.entries, msg.values))
        operated = tuple(e for e in self.trip_elements if values.get(f"{e}.general") is True)
        return GooseVerdict(bool(operated), sub.relay_id, "", operated)


class GooseInput:
    """GOOSE from a network interface into a listener, on a thread of its own; the node takes the trips.

    `now_ns()` is the breaker's clock (the simulation's time of the next sample): TAL is judged on it, the
    clock the relays' `t` is on. A frame that does not decode is counted and said once, like every reason
    a message is ignored for; the node reads `take_trips()` on its own thread.
    """

    def __init__(self, interface: str, listener: GooseTripListener, now_ns: Callable[[], int], log: Any) -> None:
        from iq_common.iec61850.link import LinkWorker, RawLink  # a raw socket: only where GOOSE is on

        self.listener = listener
        self._now_ns = now_ns
        self._log = log
        self._trips: deque[str] = deque()
        self._said: set[str] = set()
        self.malformed = 0
        self.received = 0
        self.link = RawLink(interface, ethertypes=(0x88B8,))
        self.wire = LinkWorker(self.link, self._run, "goose_receive")
        self.wire.start()

    def _say(self, kind: str, text: str) -> None:
        if kind not in self._said:
            self._said.add(kind)
            self._log.warning(f"GOOSE ignored ({kind}): {text}")

    def _run(self) -> None:
        from iq_common.iec61850.goose import GooseDecodeError, decode_goose

        while not self.wire.stopping:
            got = self.link.recv(0.01)
            if got is None:
                continue
            self.received += 1
            try:
                msg = decode_goose(got[1])
            except GooseDecodeError as exc:
                self.malformed += 1
                self._say("malformed", str(exc))
                continue
            verdict = self.listener.receive(msg, self._now_ns())
            if verdict.reason:
                self._say(verdict.reason.split(" ")[0], verdict.reason)
            elif verdict.trip:
                self._trips.append(verdict.relay_id)

    def take_trips(self) -> list[str]:
        out = []
        while self._trips:
            out.append(self._trips.popleft())
        return out

    def close(self) -> None:
        self.wire.stop()
