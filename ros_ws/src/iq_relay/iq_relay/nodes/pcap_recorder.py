"""pcap_recorder node: the process bus as it is on the wire (SV and GOOSE frames) into a pcapng file.

Every SV (0x88BA) and GOOSE (0x88B8) frame the interface carries, with the kernel's receive timestamp, in
an Enhanced Packet Block each (iq_common.iec61850.pcap.PcapngWriter: every block flushed as written, so a
killed run leaves a readable file up to its last frame). The file is made with the first frame. Wireshark, tshark and `scripts/replay FILE.pcapng`
read it. At the end: one JSON line with the frames written per EtherType.
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Sequence
from typing import Any

from rclpy.node import Node

from iq_common.jsonline import emit
from iq_common.iec61850.link import ETHERTYPE_GOOSE, ETHERTYPE_SV, LinkWorker, RawLink, ethertype_of
from iq_common.iec61850.pcap import PcapngWriter
from iq_common.params import ParamSpec, declare
from iq_common.runtime import run_nodes

__all__ = ["PcapRecorderNode", "main"]

_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("interface", "lo", "the interface to record", read_only=True),
    ParamSpec("path", "process_bus.pcapng", "the pcapng file to write (replaced if it exists)", read_only=True),
)


class PcapRecorderNode(Node):
    def __init__(self, node_name: str = "pcap_recorder", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare(self, _PARAMETERS)
        self.interface = str(p["interface"])
        self.link = RawLink(self.interface, ethertypes=(ETHERTYPE_SV, ETHERTYPE_GOOSE))
        self.path = str(p["path"])
        self.writer: PcapngWriter | None = None  # opened with the first frame
        self.frames: Counter[str] = Counter()
        self.wire = LinkWorker(self.link, self._record, "pcap_record")
        self.wire.start()

    def _record(self) -> None:
        while not self.wire.stopping:
            got = self.link.recv(0.05)
            if got is None:
                continue
            t_ns, frame = got
            if self.writer is None:
                self.writer = PcapngWriter(self.path)
            self.writer.write(frame, t_ns, interface=self.interface)
            self.frames["sv" if ethertype_of(frame) == ETHERTYPE_SV else "goose"] += 1

    def destroy_node(self) -> None:
        self.wire.stop()  # also without finish() (a node made and destroyed in a test)
        super().destroy_node()

    def finish(self) -> None:
        self.wire.stop()
        if self.writer is not None:
            self.writer.close()
        emit({"pcap_recorder": dict(self.frames)})


def main(argv: Sequence[str] | None = None) -> int:
    return run_nodes(lambda: [PcapRecorderNode()], argv)


if __name__ == "__main__":
    sys.exit(main())
