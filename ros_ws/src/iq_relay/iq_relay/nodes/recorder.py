"""MCAP recorder: every topic of the graph, raw, into a rosbag2-layout bag on the lab's one time base.

`python -m iq_relay.nodes.recorder --out runs/case1 [--topics /bus1/sampled_values ...]`
records until SIGINT/SIGTERM, then closes the bag and prints one JSON line:
{"path": ..., "messages": {topic: n}, "sampled_values_gaps": {topic: n}, "lost": n}.

Times as rosbag2 records them, on the graph's one clock (iq_common.simclock:
the source's /clock, every node with use_sim_time): log time is the receive
time on this node's ROS clock; publish time is the publisher's header stamp,
read from the CDR bytes, where the message has one (a stamp of 0 says "no
time" in ROS and is treated as missing: then the receive time). Under
use_sim_time the receive time is unknown until the first /clock: such messages
(parameter events, start-up log lines) are held and written with the first
clock time, the earliest the graph's clock knows; a recorder that never gets a
clock writes them at close with the earliest header stamp among them, else the
wall clock (its own clock then has nothing better). The requested QoS follows rosbag2's
adaptation to the publishers' offers (rosbag2_storage Rosbag2QoS::
adapt_request_to_offers), so transient-local topics deliver their history.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from rclpy.event_handler import QoSMessageLostInfo, SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.topic_endpoint_info import TopicEndpointInfo

from iq_common.jsonline import emit
from iq_common import sv_cdr
from iq_common import topics as lab_topics
from iq_common.discovery import ReadyGate
from iq_common.params import ParamSpec, declare
from iq_common.runs import RunFilter, run_id_of
from iq_common.simclock import wall_timer
from iq_common.runtime import run_nodes
from iq_msgs.msg import StreamProgress
from iq_relay.bag import BagWriter, UnknownMessageTypeError, header_stamp_ns, load_schema, message_class, \
    offered_qos_yaml

__all__ = ["McapRecorder", "SampleCounterGaps", "request_qos", "main"]

SAMPLED_VALUES_TYPE = "iq_msgs/msg/SampledValues"


def request_qos(offers: Sequence[TopicEndpointInfo]) -> QoSProfile:
    """A subscription QoS every publisher in `offers` delivers to, keeping their history (rosbag2's rule)."""
    depth = max((o.qos_profile.depth for o in offers), default=0)
    # Fast DDS reports no history for remote writers (depth 0): then keep everything rather than guess.
    qos = (QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth) if depth > 1
           else QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1))
    reliable = all(o.qos_profile.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = all(o.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    qos.reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return qos


class SampleCounterGaps:
    """Counts breaks in a SampledValues stream's sample counter: a batch not starting where the last one ended."""

    def __init__(self) -> None:
        self.gaps = 0
        self._next_sample: int | None = None

    def observe(self, first_sample: int, n_samples: int) -> None:
        if self._next_sample is not None and first_sample != self._next_sample:
            self.gaps += 1
        self._next_sample = first_sample + n_samples


# The graph's own topics and the QoS their publishers offer (iq_common.topics).
_LAB_TOPICS = (
    (lab_topics.SAMPLED_VALUES, SAMPLED_VALUES_TYPE, lab_topics.SAMPLED_VALUES_QOS),
    (lab_topics.FAULT_EVENTS, "iq_msgs/msg/FaultEvent", lab_topics.EVENTS_QOS),
    (lab_topics.TRIPS, "iq_msgs/msg/Trip", lab_topics.EVENTS_QOS),
    (lab_topics.TEST_TRIPS, "iq_msgs/msg/Trip", lab_topics.EVENTS_QOS),
    (lab_topics.RELAY_STATE, "iq_msgs/msg/RelayState", lab_topics.STATE_QOS),
)


DRAIN_BOUND_S = 5.0  # at shutdown, queued messages are recorded for at most this long (the supervisor waits 10 s)
_PERIOD_S = (0.05, 10.0)  # the discovery and flush timers: from 20 Hz (a wall timer's useful floor) to 10 s


def _default_bag_dir() -> str:
    return datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")  # rosbag2's default bag name


# Every setting is fixed for the recording's life (read_only): a bag is written with one configuration.
_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("output_dir", "", "bag directory to create (empty: rosbag2_YYYY_MM_DD-HH_MM_SS here)", read_only=True),
    ParamSpec("topics", [], "topics to record (empty: every topic)", read_only=True),
    ParamSpec("discovery_period_s", 0.5, "how often to look for new topics, s", _PERIOD_S, read_only=True),
    ParamSpec("flush_period_s", 0.25, "how often the chunk in progress is written out; a killed recorder loses at "
                                      "most this, s", _PERIOD_S, read_only=True),
    ParamSpec("progress_every_batches", 0, "publish StreamProgress every this many recorded batches, so the "
                                           "simulator in max pacing never outruns the recorder (0: never)",
              (0, 100000), read_only=True),
    ParamSpec("run_id", "", "record only this run's lab messages (iq_msgs types); other runs' on the domain are "
                            "counted, not recorded (empty: record every run)", read_only=True),
    ParamSpec("expect_publishers", [""], "TOPIC:NODE entries: report ready only once each is discovered "
                                         "(iq_common.discovery)", read_only=True),
)


class McapRecorder(Node):
    def __init__(self, node_name: str = "mcap_recorder", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare(self, _PARAMETERS)
        out: str = p["output_dir"]
        topics: list[str] = p["topics"]
        discovery_s: float = p["discovery_period_s"]
        flush_s: float = p["flush_period_s"]
        self._progress_every = int(p["progress_every_batches"])
        self.run = RunFilter(p["run_id"], self.get_logger().warning)
        self._gate = ReadyGate(self, p["expect_publishers"], self._report_ready)
        self._progress_pub = self.create_publisher(StreamProgress, lab_topics.STREAM_PROGRESS, lab_topics.EVENTS_QOS)
        self._sv_batches = 0
        self._next_sample, self._reported, self._sv_id = 0, -1, ""
        wall_timer(self, 0.02, self._flush_progress)  # wall time, also under use_sim_time
        self._wanted = {t if t.startswith("/") else "/" + t for t in topics}
        self._bag = BagWriter(Path(out or _default_bag_dir()))
        self._recording: dict[str, tuple[Subscription, Callable[[bytes], None]]] = {}  # topic: (raw sub, handler)
        self._unrecordable: set[str] = set()
        self._gaps: dict[str, SampleCounterGaps] = {}
        self._latest_stamp_ns: int | None = None
        self._held: list[tuple[str, bytes, int]] = []  # (topic, data, header stamp or 0) before the first clock
        self.lost = 0
        self._closed = False
        wall_timer(self, discovery_s, self._discover)
        wall_timer(self, flush_s, self._flush)
        # The lab's own topics are subscribed at once, before any publisher exists, so that
        # nothing published after this node reports ready can be missed; others by discovery.
        for topic, type_name, qos in _LAB_TOPICS:
            if not self._wanted or topic in self._wanted:
                self._subscribe(topic, type_name, (), offered=qos)
        self._gate.check()
        self._discover()
        self.get_logger().info(f"recording to {self._bag.mcap_path}")

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recording or topic in self._unrecordable:
                continue
            if self._wanted and topic not in self._wanted:
                continue
            if any(part.startswith("_") for part in topic.split("/")):
                continue  # hidden topics (services, actions), as rosbag2 leaves them out by default
            offers = self.get_publishers_info_by_topic(topic)
            if not offers:
                continue  # only subscribers so far: no offer to adapt the QoS to yet
            self._subscribe(topic, types[0], offers)

    def _subscribe(self, topic: str, type_name: str, offers: Sequence[TopicEndpointInfo],
                   offered: QoSProfile | None = None) -> None:
        try:
            msg_type = message_class(type_name)
            header_first = load_schema(type_name).header_first
            profiles = [offered] if offered is not None else [o.qos_profile for o in offers]
            self._bag.add_topic(topic, type_name, offered_qos_yaml(profiles))
        except UnknownMessageTypeError as exc:
            self._unrecordable.add(topic)
            self.get_logger().warning(f"not recording {topic}: {exc}")
            return
        if type_name == SAMPLED_VALUES_TYPE:
            self._gaps[topic] = SampleCounterGaps()

        lab_type = type_name.startswith("iq_msgs/")

        def on_message(data: bytes) -> None:
            if lab_type and not self._ours(topic, data):
                return
            self._record(topic, header_first, data)

        qos = offered if offered is not None else request_qos(offers)
        try:
            sub = self.create_subscription(msg_type, topic, on_message, qos, raw=True,
                                           event_callbacks=SubscriptionEventCallbacks(message_lost=self._on_lost))
        except UnsupportedEventTypeError:  # an RMW without the message-lost event: gaps are still counted
            sub = self.create_subscription(msg_type, topic, on_message, qos, raw=True)
        self._recording[topic] = (sub, on_message)
        self.get_logger().info(f"recording {topic} ({type_name})")

    def _ours(self, topic: str, data: bytes) -> bool:
        """A lab message of this recorder's run (or one that does not parse: recorded as it came)."""
        run_id = run_id_of(data)
        return run_id is None or self.run.admits(run_id, f"messages on {topic} (not recorded)")

    def _record(self, topic: str, header_first: bool, data: bytes) -> None:
        stamp_ns = (header_stamp_ns(data) or 0) if header_first else 0  # 0: no stamp (ROS's "unset")
        if stamp_ns > 0:
            self._latest_stamp_ns = stamp_ns
        received_ns = self._received_ns()
        if received_ns is None:
            self._held.append((topic, data, stamp_ns))
        else:
            self._bag.write(topic, data, log_time_ns=received_ns, publish_time_ns=stamp_ns or received_ns)
        gaps = self._gaps.get(topic)
        if gaps is not None:
            try:
                frame = sv_cdr.decode(data, samples=False)  # the counter is all the gap count needs
            except sv_cdr.CdrError as exc:  # recorded as it came; the relays refuse it
                self.get_logger().warning(f"unreadable message on {topic} recorded as it is: {exc}")
                return
            n = frame.lengths[0]
            gaps.observe(frame.first_sample, n)
            self._sv_batches += 1
            self._next_sample, self._sv_id = frame.first_sample + n, frame.sv_id
            if self._gate.open and self._progress_every and self._sv_batches % self._progress_every == 0:
                self._publish_progress(self._next_sample, frame.sv_id)

    def _received_ns(self) -> int | None:
        """Now on this node's clock (the sim clock under use_sim_time); None before its first /clock."""
        now_ns = self.get_clock().now().nanoseconds
        if now_ns <= 0:
            return None
        if self._held:
            self._write_held(now_ns)
        return now_ns

    def _write_held(self, at_ns: int) -> None:
        held, self._held = self._held, []
        for topic, data, stamp_ns in held:
            self._bag.write(topic, data, log_time_ns=at_ns, publish_time_ns=stamp_ns or at_ns)

    def _flush(self) -> None:
        self._received_ns()  # held messages go out once the clock has come, also when nothing else arrives
        self._bag.flush()

    def _report_ready(self) -> None:
        """Ready: the first progress report, once every expected publisher is discovered."""
        if self._progress_every:
            self._publish_progress(self._next_sample, self._sv_id)

    def _flush_progress(self) -> None:
        """Progress not yet reported goes out (a producer in max pacing waits for the stream's end)."""
        if self._gate.check() and self._progress_every and self._next_sample > self._reported:
            self._publish_progress(self._next_sample, self._sv_id)

    def _publish_progress(self, next_sample: int, sv_id: str = "") -> None:
        self._reported = next_sample
        msg = StreamProgress(run_id=self.run.run_id, consumer=self.get_name(), sv_id=sv_id, next_sample=next_sample)
        if self._latest_stamp_ns is not None:
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self._latest_stamp_ns, 1_000_000_000)
        self._progress_pub.publish(msg)

    def _on_lost(self, info: QoSMessageLostInfo) -> None:
        self.lost += info.total_count_change
        self.get_logger().warning(f"the middleware reports {info.total_count_change} lost messages")

    def is_done(self) -> bool:
        return False  # records until the runtime is told to stop

    def finish(self) -> None:
        if self._closed:
            return
        self._closed = True
        drained = self._drain()
        if drained:
            self.get_logger().info(f"recorded {drained} messages still queued at shutdown")
        if self._received_ns() is None and self._held:  # no clock ever came
            self._write_held(min((s for _, _, s in self._held if s > 0), default=time.time_ns()))
        self._bag.custom_data.update({"iq_relay.lost_messages": str(self.lost),
                                      "iq_relay.sampled_values_gaps": json.dumps(self.gaps()),
                                      "iq_relay.run_id": self.run.run_id,
                                      "iq_relay.other_runs_not_recorded": json.dumps(self.run.foreign)})
        self._bag.close()
        emit({"path": str(self._bag.path), "messages": self._bag.message_counts,
              "sampled_values_gaps": self.gaps(), "lost": self.lost})

    def _drain(self, bound_s: float = DRAIN_BOUND_S) -> int:
        """Take and record what the middleware has delivered but no callback has served yet.

        A recorder behind a busy graph (the process bus puts two streams and four more processes on two
        cores) can be a second behind when it is told to stop: the runtime's short drain then leaves the
        last trips in the queue. Here each subscription is emptied, topic by topic, for at most bound_s
        (a source still publishing cannot hold the shutdown)."""
        until = time.monotonic() + bound_s
        n = 0
        for sub, on_message in list(self._recording.values()):
            while time.monotonic() < until:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                on_message(taken[0])
                n += 1
        return n

    def gaps(self) -> dict[str, int]:
        return {topic: g.gaps for topic, g in self._gaps.items()}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mcap_recorder", description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="bag directory to create (default: rosbag2_YYYY_MM_DD-HH_MM_SS)")
    parser.add_argument("--topics", nargs="+", default=[], help="topics to record (default: every topic)")
    args, ros_args = parser.parse_known_args(argv)
    overrides: list[Parameter[Any]] = [Parameter("topics", Parameter.Type.STRING_ARRAY, args.topics)] if args.topics else []
    if args.out:
        overrides.append(Parameter("output_dir", Parameter.Type.STRING, args.out))
    return run_nodes(lambda: [McapRecorder(parameter_overrides=overrides)], ros_args)


if __name__ == "__main__":
    sys.exit(main())
