"""Sampled-value monitor: counts batches, checks each one and the counter's continuity.

`python -m iq_relay.sv_monitor --expect 200` ends once 200 batches arrived
(or after --idle-timeout seconds without any) and prints what arrived.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from rclpy.node import Node

from iq_common.jsonline import emit
from iq_common import topics
from iq_common.runtime import run_nodes
from iq_msgs.msg import SampledValues
from iq_relay.stream import StreamError, batch_from_msg


class SampledValuesMonitor(Node):
    def __init__(self, expect: int, idle_timeout_s: float, max_s: float) -> None:
        super().__init__("sv_monitor")
        self._expect = expect
        self._idle_timeout_s = idle_timeout_s
        self._deadline = time.monotonic() + max_s if max_s > 0 else float("inf")
        self.batches = 0
        self.samples = 0
        self.rejected = 0
        self.discontinuities = 0
        self._next_sample: int | None = None
        self._last_arrival = time.monotonic()
        self.create_subscription(SampledValues, topics.SAMPLED_VALUES, self._on_batch, topics.SAMPLED_VALUES_QOS)

    def _on_batch(self, msg: SampledValues) -> None:
        self._last_arrival = time.monotonic()
        try:
            batch = batch_from_msg(msg)
        except StreamError as exc:
            self.rejected += 1
            self.get_logger().warning(str(exc))
            return
        if self._next_sample is not None and batch.first_sample != self._next_sample:
            self.discontinuities += 1
        self._next_sample = batch.end_sample
        self.batches += 1
        self.samples += batch.n

    def is_done(self) -> bool:
        if time.monotonic() > self._deadline:
            return True
        if self._expect and self.batches + self.rejected >= self._expect:
            return True
        return self.batches > 0 and time.monotonic() - self._last_arrival > self._idle_timeout_s

    def finish(self) -> None:
        emit({"received_batches": self.batches, "samples": self.samples,
              "rejected": self.rejected, "discontinuities": self.discontinuities})


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sv_monitor", description=__doc__.splitlines()[0])
    parser.add_argument("--expect", type=int, default=0, help="end after this many batches (0: only on idle)")
    parser.add_argument("--idle-timeout", type=float, default=3.0, help="end after this many seconds without a batch")
    parser.add_argument("--max-seconds", type=float, default=0.0, help="end after this many seconds in any case (0: no limit)")
    args, ros_args = parser.parse_known_args(argv)
    return run_nodes(lambda: [SampledValuesMonitor(args.expect, args.idle_timeout, args.max_seconds)], ros_args)


if __name__ == "__main__":
    sys.exit(main())
