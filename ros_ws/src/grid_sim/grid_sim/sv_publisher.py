"""sv_publisher node: the simulator's `/bus1/sampled_values` as IEC 61850-9-2 frames on a network interface.

The lab's merging unit (grid_sim.merging_unit): each batch of the stream becomes SV frames of the
profile (9-2LE by default: 80 samples a cycle, one ASDU a frame; or IEC 61869-9: 4800 Hz, two ASDUs a
frame), which leave on the wall clock at the stream's own pace, held back by `delay_ms` behind the
stream so that a batch's frames can go out evenly. The simulator must produce the stream at the
profile's rate (`sample_rate_hz` of grid_sim: 4000 at 50 Hz for 9-2LE); another rate is refused with
the rate to set.

The frames are sent from a thread of their own that sleeps to each frame's instant; at the end the node
prints one JSON line: frames sent, late frames (their batch came after their instant) and the
departure lateness p50/p99/max on the monotonic clock (the wire's figures come from a capture:
scripts/bench process-bus).
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from rclpy.node import Node

from grid_sim.merging_unit import DueFrame, MergingUnit
from iq_common.jsonline import emit
from iq_common import sv_cdr, topics
from iq_common.discovery import NOT_GATING
from iq_common.iec61850 import sv
from iq_common.iec61850.link import LinkWorker, RawLink
from iq_common.params import ParamSpec, declare
from iq_common.runs import RunFilter
from iq_common.runtime import run_nodes
from iq_common.simclock import wall_timer
from iq_msgs.msg import SampledValues, StreamProgress

__all__ = ["SvPublisherNode", "main"]

_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("interface", "lo", "network interface the frames leave on", read_only=True),
    ParamSpec("profile", "9-2LE", "9-2LE (80 samples a cycle, 1 ASDU a frame) or 61869-9 (4800 Hz, 2 ASDUs)",
              read_only=True),
    ParamSpec("f_hz", 50.0, "nominal frequency", (1.0, 1000.0), read_only=True),
    ParamSpec("sv_id", "IQLAB_MU01", "svID of the stream", read_only=True),
    ParamSpec("app_id", 0x4000, "APPID (IEC 61850-9-2: 0x4000-0x7FFF)", (0x4000, 0x7FFF), read_only=True),
    ParamSpec("dst_mac", sv.DEFAULT_SV_DST_MAC, "destination multicast MAC (01-0C-CD-04-xx-xx)", read_only=True),
    ParamSpec("src_mac", "02:00:00:00:4d:55", "source MAC (a locally administered address)", read_only=True),
    ParamSpec("vlan_id", -1, "802.1Q VLAN id (-1: untagged, 0: priority tag only)", (-1, 4094), read_only=True),
    ParamSpec("vlan_priority", 4, "802.1Q priority (IEC 61850-9-2 Annex C: 4)", (0, 7), read_only=True),
    ParamSpec("smp_synch", 2, "smpSynch sent (0 none, 1 local, 2 global: the lab's epoch is a whole second)",
              (0, 2), read_only=True),
    # 4 ms: four 1 ms batches of slack, above the p99 of the stream's DDS delivery (README: ~1 ms).
    ParamSpec("delay_ms", 4.0, "frames leave this long after their samples' stream time", (0.0, 1000.0),
              read_only=True),
    ParamSpec("run_id", "", "the run whose stream is sent (empty: any)", read_only=True),
)


class SvPublisherNode(Node):
    def __init__(self, node_name: str = "sv_publisher", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare(self, _PARAMETERS)
        self._p = p
        self.run = RunFilter(str(p["run_id"]), self.get_logger().warning)
        self._cfg: dict[str, Any] = dict(profile=str(p["profile"]), f_hz=float(p["f_hz"]), sv_id=str(p["sv_id"]),
                         app_id=int(p["app_id"]), dst_mac=str(p["dst_mac"]), src_mac=str(p["src_mac"]),
                         vlan_id=None if int(p["vlan_id"]) < 0 else int(p["vlan_id"]),
                         vlan_priority=int(p["vlan_priority"]), smp_synch=int(p["smp_synch"]))
        sv.SvConfig(**self._cfg)  # every setting checked now (SvConfigError names the bad one)
        self.link = RawLink(str(p["interface"]), ethertypes=(0x88BA,))  # sends; what it would hear is not read
        self.mu: MergingUnit | None = None
        self._conf_rev: int | None = None
        self._queue: deque[DueFrame] = deque()
        self._wake = threading.Condition()
        self.sent = 0
        self.lateness_ns: list[int] = []
        self.wire = LinkWorker(self.link, self._send, "sv_send", wake=self._wake)
        self.wire.start()
        self.create_subscription(SampledValues, topics.SAMPLED_VALUES, self._on_batch, topics.SAMPLED_VALUES_QOS,
                                 raw=True)
        self._ready_pub = self.create_publisher(StreamProgress, topics.STREAM_PROGRESS, topics.EVENTS_QOS)
        wall_timer(self, 0.2, self._announce)

    def _announce(self) -> None:
        # A consumer of the stream that never holds it back: it paces itself on the wall clock.
        self._ready_pub.publish(StreamProgress(run_id=self.run.run_id, consumer=self.get_name(),
                                               next_sample=NOT_GATING))

    def _on_batch(self, data: bytes) -> None:
        now = time.monotonic_ns()
        f = sv_cdr.decode(data)
        if not self.run.admits(f.run_id, "sampled values"):
            return
        if self.mu is None or f.conf_rev != self._conf_rev:
            # The stream's confRev is the frames' (a reconfigured stream is a new configuration on the wire).
            cfg = sv.SvConfig(**{**self._cfg, "conf_rev": int(f.conf_rev)})
            self.mu = MergingUnit(sv.SvEncoder(cfg), f.sample_rate_hz, delay_s=float(self._p["delay_ms"]) / 1e3)
            self._conf_rev = f.conf_rev
        x = f.samples
        frames = self.mu.frames(f.first_sample, x[:, 0:3], x[:, 3:6], int(f.quality), now)
        with self._wake:
            self._queue.extend(frames)
            self._wake.notify()

    def _send(self) -> None:
        while not self.wire.stopping:
            with self._wake:
                while not self._queue and not self.wire.stopping:
                    self._wake.wait(0.05)
                if self.wire.stopping:
                    return
                item = self._queue.popleft()
            wait = item.due_ns - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait / 1e9)
            self.link.send(item.frame)
            self.lateness_ns.append(time.monotonic_ns() - item.due_ns)
            self.sent += 1

    def stats(self) -> dict[str, Any]:
        late = np.array(self.lateness_ns[1:] or [0]) / 1e3
        return {"frames": self.sent, "late_frames": self.mu.late_frames if self.mu else 0,
                "lateness_us": {"p50": round(float(np.percentile(late, 50)), 1),
                                "p99": round(float(np.percentile(late, 99)), 1), "max": round(float(late.max()), 1)}}

    def destroy_node(self) -> None:
        self.wire.stop()  # also without finish() (a node made and destroyed in a test)
        super().destroy_node()

    def finish(self) -> None:
        # What was queued still goes out (the last batch's frames are due within delay_ms).
        deadline = time.monotonic() + float(self._p["delay_ms"]) / 1e3 + 0.5
        while self._queue and time.monotonic() < deadline:
            time.sleep(0.001)
        self.wire.stop()
        emit({"sv_publisher": self.stats()})


def main(argv: Sequence[str] | None = None) -> int:
    # Two threads share the interpreter here (the wire's and the executor's): hand the GIL over every 50 µs
    # instead of Python's 5 ms, or a frame waits for the other thread's time slice.
    sys.setswitchinterval(5e-5)
    return run_nodes(lambda: [SvPublisherNode()], argv)


if __name__ == "__main__":
    sys.exit(main())
