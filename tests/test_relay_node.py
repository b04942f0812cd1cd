"""A relay node (its own process) fed a damaged stream over DDS: it blocks, says why, re-arms, never trips."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from _procs import finish, start
from _ros import Spinner, snapshot
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from iq_common import topics
from grid_sim.emt import Scenario, simulate
from iq_common.timebase import sample_stamp_ns, split_ns
from iq_msgs.msg import SampledValues, StreamProgress, Trip

pytestmark = pytest.mark.ros

EPOCH_NS = 1_800_000_000 * 10**9
N = 5


def make_msg(first: int, v: np.ndarray, i: np.ndarray, quality: int = 0) -> SampledValues:
    msg = SampledValues(sv_id="MU01", conf_rev=1, first_sample=first, sample_rate_hz=5000.0, quality=quality)
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(sample_stamp_ns(EPOCH_NS, first, 5000.0))
    msg.va, msg.vb, msg.vc = (v[:, k].tolist() for k in range(3))
    msg.ia, msg.ib, msg.ic = (i[:, k].tolist() for k in range(3))
    return msg


@pytest.mark.parametrize("kind", ["td21", "quad"])
def test_gap_nan_and_invalid_quality_block_report_rearm_and_never_trip(kind: str) -> None:
    rec = simulate(Scenario(source="SG", fault_type="none", duration_s=1.0))
    # Defects, each of which would look like a fault to an element that took the data as it came:
    # a gap of 35 samples (a phase jump), a batch of NaN, an invalid batch holding zeros
    # (a collapsed voltage with no current), and a message cut short (bytes that do not parse).
    gap_at, nan_at, invalid_at, cut_at = 1000, 2000, 3500, 4200
    GAP = 35  # samples, 7 batches
    relay = start("iq_relay.nodes.relay", kind, "--ros-args", "-r", f"__node:={kind}_under_test",
                  "-p", "stall_timeout_s:=0.0")
    try:
        with Spinner("stream_injector") as s:
            trips = s.collect(topics.TRIPS, Trip, topics.EVENTS_QOS)
            diags = s.collect(topics.DIAGNOSTICS, DiagnosticArray, 100)
            progress = s.collect(topics.STREAM_PROGRESS, StreamProgress, topics.EVENTS_QOS)
            pub = s.node.create_publisher(SampledValues, topics.SAMPLED_VALUES, topics.SAMPLED_VALUES_QOS)
            s.wait_for(lambda: bool(progress), 30, "the relay to come up")
            total = rec.v.shape[0]
            for k in range(0, total, N):
                v, i, quality = rec.v[k:k + N], rec.i[k:k + N], 0
                if gap_at <= k < gap_at + GAP:
                    continue
                if k == nan_at:
                    v = v.copy()
                    v[2, 1] = np.nan
                if k == invalid_at:
                    v, i, quality = np.zeros_like(v), np.zeros_like(i), SampledValues.VALIDITY_INVALID
                if k == cut_at:  # published as raw bytes, the last 20 missing
                    pub.publish(bytes(serialize_message(make_msg(k, v, i)))[:-20])
                    continue
                pub.publish(make_msg(k, v, i, quality))
                # Lockstep with the relay: at most 20 batches in flight.
                s.wait_for(lambda: progress[-1].next_sample >= k - 20 * N, 10, "relay progress")  # noqa: B023 (called here)
            s.wait_for(lambda: progress[-1].next_sample >= total, 10, "the relay to process the whole stream")
            time.sleep(1.2)  # one more periodic diagnostics message
            statuses = [st for d in snapshot(diags, s.lock) for st in d.status]
            trip_list = snapshot(trips, s.lock)
    finally:
        relay.send_signal(2)
        code, _, err = finish(relay)
    assert code == 130, err  # stopped by SIGINT, shut down cleanly
    assert trip_list == []
    reasons = [st.message for st in statuses if st.level == DiagnosticStatus.ERROR]
    assert any(f"gap: samples {gap_at}..{gap_at + GAP - 1} missing" in r for r in reasons), reasons
    assert any("NaN" in r for r in reasons), reasons
    assert any("quality invalid" in r for r in reasons), reasons
    assert any("unreadable SampledValues" in r for r in reasons), reasons
    # Re-armed after each fault, and armed at the end.
    assert sum(st.message == "armed" for st in statuses) >= 3
    assert statuses[-1].message == "armed"


def test_a_setting_out_of_range_is_refused_with_the_reason() -> None:
    from iq_relay.nodes.relay import TD21RelayNode

    with Spinner("settings_probe") as s:
        node = TD21RelayNode("td21_settings_under_test", context=s.context)
        try:
            result = node.set_parameters([Parameter("k_restraint", value=0.5)])[0]
            # Outside the descriptor's envelope: refused by rclpy with the range.
            assert not result.successful and "k_restraint" in result.reason and "Min: 1.0" in result.reason
            # Inside the envelope but not valid for the element (an open interval): the core's reason.
            result = node.set_parameters([Parameter("reach", value=1.5)])[0]
            assert not result.successful and "reach" in result.reason and "(0, 1.5)" in result.reason
            assert node.channel.settings.reach == 0.8  # unchanged
            result = node.set_parameters([Parameter("reach", value=1.49)])[0]
            assert result.successful and node.channel.settings.reach == 1.49
            result = node.set_parameters([Parameter("criterion", value="fastest")])[0]
            assert not result.successful and "criterion" in result.reason
        finally:
            node.destroy_node()


def test_the_relay_says_it_is_ready_only_once_it_hears_a_publisher_of_the_stream() -> None:
    # Its ready announcement lets a producer start the stream: announced while the relay's reader has not
    # yet matched the producer's writer, the first batches would be dropped by the reader.
    relay = start("iq_relay.nodes.relay", "quad", "--ros-args", "-r", "__node:=quad_ready_under_test")
    try:
        with Spinner("ready_probe") as s:
            progress = s.collect(topics.STREAM_PROGRESS, StreamProgress, topics.EVENTS_QOS)
            s.wait_for(lambda: any(i.node_name == "quad_ready_under_test"
                                   for i in s.node.get_publishers_info_by_topic(topics.STREAM_PROGRESS)),
                       30, "the relay to come up")
            time.sleep(1.0)  # 50 of its 20 ms checks
            before = snapshot(progress, s.lock)
            pub = s.node.create_publisher(SampledValues, topics.SAMPLED_VALUES, topics.SAMPLED_VALUES_QOS)
            s.wait_for(lambda: bool(progress), 10, "the ready announcement")
            (ready,) = snapshot(progress, s.lock)[:1]
            del pub
    finally:
        relay.send_signal(2)
        code, _, err = finish(relay)
    assert code == 130, err
    assert before == []
    assert ready.consumer == "quad_ready_under_test" and ready.next_sample == 0
