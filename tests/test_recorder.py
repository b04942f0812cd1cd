"""The MCAP recorder over real Fast DDS: every batch recorded on the one time base, and a killed recorder's bag."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from _procs import finish, last_json, start
from iq_common import topics
from iq_common.runtime import EXIT_INTERRUPTED
from iq_common.timebase import join_ns
from rclpy.parameter import Parameter
from iq_relay.bag import TruncatedBagError, decode_message, load_bag, read_bag

pytestmark = pytest.mark.ros

BATCHES = 500
BATCH = 5  # sv_smoke's default: 1 ms at 5 kHz


def test_recorder_records_every_batch_with_the_header_stamp_as_publish_time(tmp_path: Path) -> None:
    bag_dir = tmp_path / "run"
    recorder = start("iq_relay.nodes.recorder", "--out", str(bag_dir))
    publisher = start("grid_sim.sv_smoke", "--batches", str(BATCHES))  # starts once the recorder subscribed
    code_pub, _, err_pub = finish(publisher)
    assert code_pub == 0, err_pub
    recorder.send_signal(signal.SIGINT)
    code, out, err = finish(recorder)
    assert code == EXIT_INTERRUPTED, err
    summary = last_json(out)
    assert summary["path"] == str(bag_dir)
    assert summary["messages"][topics.SAMPLED_VALUES] == BATCHES
    assert summary["sampled_values_gaps"] == {topics.SAMPLED_VALUES: 0}
    assert summary["lost"] == 0

    report = load_bag(bag_dir)
    assert report.complete, report.problems
    assert (bag_dir / "metadata.yaml").is_file()
    records = [r for r in report.records if r.topic == topics.SAMPLED_VALUES]
    batches = [decode_message(r) for r in records]
    assert [b.first_sample for b in batches] == [k * BATCH for k in range(BATCHES)]
    for record, batch in zip(records, batches):
        assert record.publish_time_ns == join_ns(batch.header.stamp.sec, batch.header.stamp.nanosec)
    # Log time: the receive time on the recorder's clock (no use_sim_time here: the system clock), never 0.
    assert all(r.log_time_ns > 1_700_000_000 * 10**9 for r in report.records)


def test_recorder_killed_mid_run_leaves_a_bag_readable_up_to_the_break(tmp_path: Path) -> None:
    bag_dir = tmp_path / "killed"
    mcap = bag_dir / "killed_0.mcap"
    recorder = start("iq_relay.nodes.recorder", "--out", str(bag_dir))
    publisher = start("grid_sim.sv_smoke", "--batches", "20000")
    try:
        # Kill once several flushed chunks are on disk; the deadline only keeps a broken run from hanging.
        deadline = time.monotonic() + 60.0
        while not (mcap.is_file() and mcap.stat().st_size > 100_000):
            assert recorder.poll() is None, finish(recorder)[2]
            assert time.monotonic() < deadline, "the recorder wrote no data"
            time.sleep(0.05)
        recorder.kill()
        recorder.wait()
    finally:
        publisher.send_signal(signal.SIGINT)
        finish(publisher)
        if recorder.poll() is None:
            recorder.kill()
        finish(recorder)

    report = load_bag(bag_dir)
    (problem,) = report.problems
    assert isinstance(problem, TruncatedBagError)
    assert "truncated" in str(problem) and "messages recovered" in str(problem)
    batches = [decode_message(r) for r in report.records if r.topic == topics.SAMPLED_VALUES]
    assert len(batches) > 100
    assert [b.first_sample for b in batches] == [k * BATCH for k in range(len(batches))]
    with pytest.raises(TruncatedBagError):
        for _ in read_bag(bag_dir):
            pass


def test_recorder_records_what_is_still_queued_when_it_is_stopped(tmp_path: Path, ros_context: object) -> None:
    """A recorder that falls behind (the process bus's load) is told to stop with messages delivered but
    not yet served: finish() records them all, trips included, instead of closing the bag without them."""
    from rclpy.node import Node

    from iq_msgs.msg import Trip
    from iq_relay.nodes.recorder import McapRecorder

    recorder = McapRecorder(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path / "bag"))])
    relay = Node("quad", context=ros_context)
    try:
        pub = relay.create_publisher(Trip, topics.TRIPS, topics.EVENTS_QOS)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the recorder's subscription was not matched"
            time.sleep(0.02)
        for k in range(20):
            pub.publish(Trip(relay_id="quad", element="quad.zone1", sample=1000 + k, operate=k % 2 == 0))
        time.sleep(0.5)  # delivered into the recorder's reader; its node is never spun
        recorder.finish()
    finally:
        relay.destroy_node()
        recorder.destroy_node()
    trips = [decode_message(r) for r in read_bag(tmp_path / "bag") if r.topic == topics.TRIPS]
    assert [t.sample for t in trips] == [1000 + k for k in range(20)]
