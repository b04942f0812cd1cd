"""comparison_logger node: every relay's trips judged against the simulator's ground truth.

Subscribes `/grid_sim/fault_events` and `/relays/trips` (and `/relays/state` to
learn which relays and elements run, so a relay that never trips still gets
its row). At the end of each case it writes one row per relay element
(iq_relay.comparison) to OUT_DIR/comparison.csv and .json and prints the
table; trips on `/relays/test_trips` are counted apart and never judged as
trips.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclpy.node import Node

from iq_common.jsonline import emit, write_lines
from iq_common import topics
from iq_common.discovery import NOT_GATING, ReadyGate
from iq_common.params import ParamSpec, declare
from iq_common.runs import RunFilter
from iq_common.simclock import wall_timer
from iq_common.runtime import run_nodes
from iq_msgs.msg import FaultEvent, RelayState, StreamProgress, Trip
from iq_relay.comparison import (ComparisonRow, Zone, assemble_case, case_info, format_table, write_json,
                                 write_rows)

__all__ = ["ComparisonLogger", "main"]

# Trips of a case can still be in flight on their own topic when the case-end event
# arrives (DDS orders messages per topic, not across topics): wait this long.
SETTLE_S = 0.5


class _Heard:
    """What one relay said in the open case: its states, the last sample it was armed at, a trip."""

    def __init__(self) -> None:
        self.states = 0
        self.last_armed: int | None = None  # the latest sample of a state not blocked
        self.reason = ""
        self.tripped = False

    def state(self, msg: RelayState) -> None:
        self.states += 1
        if msg.blocked:
            self.reason = msg.blocked_reason
        else:
            self.last_armed = max(int(msg.sample), self.last_armed if self.last_armed is not None else -1)


_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("out_dir", "out/latest", "where comparison.csv/.json go"),
    ParamSpec("relays", [""], "relay elements expected in every case, as relay_id/element/criterion "
                              "(learnt from /relays/state too)"),
    # The range is an envelope against typing errors: a lab run has one case, a sweep starts a graph per case.
    ParamSpec("exit_after_cases", 1, "end the node after this many cases (0: run until stopped)", (0, 1_000_000)),
    # Envelope: a relay states every few ms (state_every_batches); an hour of silence is no outage to wait for.
    ParamSpec("outage_timeout_s", 0.3, "a relay whose RelayState stops for this long while others go on is out of "
                                       "service", (0.0, 3600.0)),
    ParamSpec("arrivals_file", "", "if set, each live trip's arrival (CLOCK_MONOTONIC ns) is written to this JSON "
                                   "file at the end, for latency measurements (scripts/bench graph)"),
    ParamSpec("run_id", "", "the run this logger judges: events, trips and states of other runs are ignored "
                            "(empty: take any)"),
    ParamSpec("expect_publishers", [""], "TOPIC:NODE entries: announce ready (StreamProgress, not gating the "
                                         "stream) only once each is discovered, so no relay's trip or state is "
                                         "missed (iq_common.discovery)"),
)


class ComparisonLogger(Node):
    def __init__(self, node_name: str = "comparison_logger", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare(self, _PARAMETERS)
        self._arrivals_file = str(p["arrivals_file"])
        self.run = RunFilter(str(p["run_id"]), self.get_logger().warning)
        self.arrivals: list[dict[str, Any]] = []
        self._gate = ReadyGate(self, p["expect_publishers"], self._announce_ready)
        self._ready_pub = self.create_publisher(StreamProgress, topics.STREAM_PROGRESS, topics.EVENTS_QOS)
        self._outage_timeout_s = float(p["outage_timeout_s"])
        self._last_state: dict[str, tuple[float, int]] = {}  # relay: (monotonic s, sample) of its last state
        self._state_interval: dict[str, float] = {}  # relay: its usual time between states (running mean)
        self._down: dict[str, int] = {}  # relay: sample of its last state before the outage
        self.outages: list[dict[str, Any]] = []
        self.out_dir = Path(p["out_dir"])
        self._exit_after = int(p["exit_after_cases"])
        self._elements: set[tuple[str, str, str]] = set()
        # Each element's reach and delay as its relay last stated them (RelayState): what its rows are judged
        # against; an element never heard of is judged against its kind's default (comparison.element_zone).
        self._zones: dict[tuple[str, str, str], Zone] = {}
        self._bad_zones: set[str] = set()  # relays whose states carried no usable zones (said once)
        for spec in p["relays"]:
            if spec:
                relay, element, criterion = (spec.split("/") + ["", ""])[:3]
                self._elements.add((relay, element, criterion))
        self.rows: list[ComparisonRow] = []
        self._case: FaultEvent | None = None
        self._inception: int | None = None
        self._cleared: int | None = None  # first breaker pole opening of the case
        self._first_trip: dict[tuple[str, str, str], int] = {}
        # Trips that came before their case's start event: DDS orders each writer's messages, not
        # those of different writers, so a relay's trip can overtake the simulator's CASE_START
        # (seen when the logger discovers the simulator after the relays).
        self._early_trips: list[Trip] = []
        self._closing_at: float | None = None
        self._end: int | None = None
        self._incomplete = False  # the data ended before the open case did
        # Per relay in the open case: what it said (RelayState) and whether it could decide.
        self._heard: dict[str, _Heard] = {}
        self._data_ended = False
        self.cases_done = 0
        self.test_trips = 0
        self.create_subscription(FaultEvent, topics.FAULT_EVENTS, self._on_event, topics.EVENTS_QOS)
        self.create_subscription(Trip, topics.TRIPS, self._on_trip, topics.EVENTS_QOS)
        self.create_subscription(Trip, topics.TEST_TRIPS, self._on_test_trip, topics.EVENTS_QOS)
        self.create_subscription(RelayState, topics.RELAY_STATE, self._on_state, topics.STATE_QOS)
        # Wall time (iq_common.simclock): settling, outages and discovery are measured on the steady clock.
        wall_timer(self, 0.05, self._close_if_settled)
        wall_timer(self, 0.05, self._check_outages)
        wall_timer(self, 0.02, self._gate.check)
        self._gate.check()

    def _announce_ready(self) -> None:
        self._ready_pub.publish(StreamProgress(run_id=self.run.run_id, consumer=self.get_name(),
                                               next_sample=NOT_GATING))

    def _on_event(self, msg: FaultEvent) -> None:
        if not self.run.admits(msg.run_id, "fault events"):
            return
        if msg.event == FaultEvent.EVENT_CASE_START and (self._case is None or msg.case_id != self._case.case_id):
            self._close_case()
            self._case, self._inception, self._cleared, self._first_trip = msg, None, None, {}
            self._heard = {}
            early, self._early_trips = self._early_trips, []
            for trip in early:
                if trip.sample >= msg.sample:
                    self._count_trip(trip)
        elif msg.event == FaultEvent.EVENT_FAULT_INCEPTION:
            self._inception = int(msg.inception_sample)
        elif msg.event == FaultEvent.EVENT_BREAKER_OPEN and self._cleared is None:
            self._cleared = int(msg.sample)
        elif msg.event == FaultEvent.EVENT_CASE_END and self._case is not None and self._closing_at is None:
            self._end = int(msg.sample)
            self._closing_at = time.monotonic()
        elif msg.event == FaultEvent.EVENT_DATA_END:
            # The end of a replay's data: a case still open there ended with the data, not by itself.
            self._data_ended = True
            if self._case is not None and self._closing_at is None:
                self._end, self._incomplete = int(msg.sample), True
                self._closing_at = time.monotonic()

    def _on_trip(self, msg: Trip) -> None:
        if not self.run.admits(msg.run_id, "trips"):
            return
        if self._arrivals_file:
            self.arrivals.append({"monotonic_ns": time.monotonic_ns(), "relay_id": msg.relay_id,
                                  "element": msg.element, "sample": int(msg.sample), "operate": bool(msg.operate)})
        self._elements.add((msg.relay_id, msg.element, msg.criterion))
        if self._case is None:
            self._early_trips.append(msg)
        else:
            self._count_trip(msg)

    def _count_trip(self, msg: Trip) -> None:
        self._heard.setdefault(msg.relay_id, _Heard()).tripped = True
        key = (msg.relay_id, msg.element, msg.criterion)
        if msg.operate and key not in self._first_trip:
            self._first_trip[key] = int(msg.sample)

    def _on_test_trip(self, msg: Trip) -> None:
        if not self.run.admits(msg.run_id, "test trips"):
            return
        self.test_trips += 1
        self.get_logger().info(f"test decision from {msg.relay_id} {msg.element} at sample {msg.sample} (not judged)")

    def _on_state(self, msg: RelayState) -> None:
        if not self.run.admits(msg.run_id, "relay states"):
            return
        for element in msg.elements:
            self._elements.add((msg.relay_id, element, msg.criterion))
        self._learn_zones(msg)
        if self._case is not None:
            self._heard.setdefault(msg.relay_id, _Heard()).state(msg)
        if msg.relay_id in self._down:
            outage = {"case_id": self._case.case_id if self._case else "", "relay": msg.relay_id,
                      "last_sample_before": self._down.pop(msg.relay_id), "first_sample_after": int(msg.sample)}
            self.outages.append(outage)
            self.get_logger().warning(f"relay {msg.relay_id} back in service: {outage}")
            write_json(self.out_dir / "outages.json", self.outages)
        now = time.monotonic()
        if msg.relay_id in self._last_state:
            gap = now - self._last_state[msg.relay_id][0]
            self._state_interval[msg.relay_id] = 0.9 * self._state_interval.get(msg.relay_id, gap) + 0.1 * gap
        self._last_state[msg.relay_id] = (now, int(msg.sample))

    def _learn_zones(self, msg: RelayState) -> None:
        reach, delay = list(msg.reach_m), list(msg.delay_s)
        usable = (len(reach) == len(delay) == len(msg.elements)
                  and all(math.isfinite(r) and r > 0.0 and math.isfinite(d) and d >= 0.0 for r, d in zip(reach, delay)))
        if not usable:
            if msg.relay_id not in self._bad_zones:
                self._bad_zones.add(msg.relay_id)
                self.get_logger().warning(
                    f"relay {msg.relay_id} states no usable reach/delay for {list(msg.elements)} (reach_m {reach}, "
                    f"delay_s {delay}): its elements are judged against their kind's default zones")
            return
        for element, r, d in zip(msg.elements, reach, delay):
            self._zones[(msg.relay_id, element, msg.criterion)] = Zone(r, d)

    def _check_outages(self) -> None:
        # After the case's end every relay falls silent: that is not an outage.
        if not self._last_state or self._case is None or self._closing_at is not None:
            return
        now = time.monotonic()
        newest = max(t for t, _ in self._last_state.values())
        furthest = max(k for _, k in self._last_state.values())
        for relay, (t, sample) in self._last_state.items():
            # Out of service: silent for much longer than it usually is while the others still report,
            # and left behind by them in the stream (not the end of the stream, nor a rare reporter).
            limit = max(self._outage_timeout_s, 5.0 * self._state_interval.get(relay, 0.0))
            if relay not in self._down and now - t > limit and now - newest < limit and sample < furthest:
                self._down[relay] = sample
                self.get_logger().error(f"relay {relay} out of service: no state since sample {sample}")

    def _close_if_settled(self) -> None:
        if self._closing_at is not None and time.monotonic() - self._closing_at > SETTLE_S:
            self._close_case()

    def _close_case(self) -> None:
        if self._case is None:
            return
        c = self._case
        # What was heard, assembled as the sweep assembles what it simulated (comparison.assemble_case).
        case = case_info(c.case_id, c.source_kind, c.fault_type, c.m_f, c.r_f_ohm, c.inception_deg, c.sample_rate_hz,
                         self._inception, cleared_sample=self._cleared, end_sample=self._end)
        elements = sorted(self._elements)
        rows = assemble_case(case, elements, self._first_trip, zones=self._zones, complete=not self._incomplete,
                             unavailable={relay: self._unavailable(relay) for relay, _, _ in elements})
        self.rows += rows
        csv_path, json_path = write_rows(self.rows, self.out_dir)
        write_lines(f"{format_table(rows)}\ncomparison: {csv_path} {json_path}")
        self._case, self._closing_at, self._end, self._incomplete = None, None, None, False
        self.cases_done += 1

    def _unavailable(self, relay: str) -> tuple[str, str] | None:
        """Why `relay` could not decide in the closing case (see comparison.judge), or None."""
        case_id = self._case.case_id if self._case is not None else ""
        heard = self._heard.get(relay)
        if heard is None or not (heard.states or heard.tripped):
            return "no data", f"no state or trip from {relay} during the case"
        start = self._inception if self._inception is not None else 0
        for o in self.outages + [{"case_id": case_id, "relay": r, "last_sample_before": k, "first_sample_after": None}
                                 for r, k in self._down.items()]:
            back = o["first_sample_after"]
            if o["relay"] == relay and o["case_id"] == case_id and (back is None or back > start):
                return "outage", (f"out of service after sample {o['last_sample_before']}"
                                  + (f" until sample {back}" if back is not None else " to the end of the case"))
        if heard.states and (heard.last_armed is None or heard.last_armed < start):
            return "blocked", f"blocked throughout the {'fault' if self._inception is not None else 'case'}: " \
                              f"{heard.reason or 'no reason given'}"
        return None

    def is_done(self) -> bool:
        if self._data_ended and self._case is None:
            return True  # nothing more will come: a replay always ends
        return self._exit_after > 0 and self.cases_done >= self._exit_after

    def finish(self) -> None:
        if self._case is not None and self._closing_at is None:
            self._incomplete = True  # stopped before its case ended (Ctrl-C, an interrupted replay)
        self._close_case()
        if self._arrivals_file:
            write_json(Path(self._arrivals_file), self.arrivals)
        for relay, sample in self._down.items():  # still out at the end
            self.outages.append({"case_id": "", "relay": relay, "last_sample_before": sample, "first_sample_after": None})
        if self.outages:
            write_json(self.out_dir / "outages.json", self.outages)
            emit({"outages": self.outages})


def main(argv: Sequence[str] | None = None) -> int:
    return run_nodes(lambda: [ComparisonLogger()], argv)


if __name__ == "__main__":
    sys.exit(main())
