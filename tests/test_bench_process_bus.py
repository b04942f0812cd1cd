"""The process-bus benchmark's trip matching (scripts/benchmarks/process_bus.py), on a capture built here with
known times: each trip is measured from the SV frame of its deciding sample to the GOOSE that raises its
element's trip, a loop joining a standing trip is not a new trip, and a trip no GOOSE announced stays
unmatched instead of borrowing the next shot's."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from iq_common.iec61850 import sv
from iq_common.iec61850.goose import GooseConfig, GooseEncoder
from iq_common.iec61850.pcap import PcapngWriter
from iq_common.iec61850.trip_blocks import block_entry, parse_blocks

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts" / "benchmarks"))
import process_bus  # noqa: E402

RATE = 4000.0
EPOCH = 1_800_000_000 * 10**9
MS = 1_000_000


def _at(sample: int) -> int:
    return EPOCH + round((sample + 1) * 1e9 / RATE) + 50_000  # the frame of `sample` on the wire


def test_each_trip_is_timed_from_its_sample_to_the_goose_that_raises_it(tmp_path: Path) -> None:
    pcap = tmp_path / "bus.pcapng"
    enc = sv.SvEncoder(sv.SvConfig(sv_id="IQLAB_MU01", src_mac="02:00:00:00:54:53"))
    blocks = [block_entry("quad", ("quad.zone1", "quad.zone2"))]
    (block,) = parse_blocks(blocks)
    goose = GooseEncoder(GooseConfig(gocb_ref=block.gocb_ref, dat_set=block.dat_set, src_mac="02:00:00:00:49:45",
                                     go_id=block.go_id, app_id=block.app_id))
    off = (False,) * 8 + (0,)
    zone1 = (True, True, False, False) + (False,) * 4 + (0,)
    zone1_more = (True, True, True, False) + (False,) * 4 + (0,)
    frames = [(_at(k), enc.encode(k % 4000, np.zeros((1, 8), np.int32), np.zeros((1, 8), np.uint32)))
              for k in list(range(7990, 8010)) + list(range(12000, 12010))]  # two shots, the second a second on
    news = [(_at(8000) + 3 * MS, 2, zone1), (_at(8003) + 4 * MS, 3, zone1_more),  # shot 1: trip, then a loop more
            (_at(8009) + 5 * MS, 4, off),  # reset
            (_at(12002) + 2 * MS, 5, zone1)]  # shot 2
    frames += [(t, goose.encode(st, 0, t, 8, list(v))) for t, st, v in news]
    frames += [(t + 4 * MS, goose.encode(st, 1, t, 2000, list(v))) for t, st, v in news]  # a repeat of each
    with PcapngWriter(pcap) as w:
        for t, f in sorted(frames):
            w.write(f, t, interface="lo")
    batches = [(k, 4, _at(k + 3) + 200_000) for k in (7992, 7996, 8000, 8004, 12000, 12004)]
    trips = [("quad", "quad.zone1", ("AB",), 8000, True, _at(8000) + 2 * MS, _at(8000) + 2 * MS + 10_000),
             ("quad", "quad.zone1", ("BC",), 8003, True, _at(8003) + MS // 2, _at(8003) + MS),  # joins: not new
             ("quad", "quad.zone1", ("AB", "BC"), 8009, False, _at(8009) + 4 * MS, _at(8009) + 4 * MS),
             ("quad", "quad.zone2", ("AB",), 8005, True, _at(8005) + MS, _at(8005) + MS),  # no GOOSE raised it
             ("quad", "quad.zone1", ("AB",), 12002, True, _at(12002) + MS, _at(12002) + MS + 20_000)]
    listener = SimpleNamespace(batches=batches, trips=trips)
    got = process_bus._transfer(pcap, listener, blocks, RATE, EPOCH)
    assert got["trips"] == 2 and got["unmatched"] == 1
    assert got["wire_ms"] == pytest.approx([3.0, 2.0])
    assert [e["sample"] for e in got["each"]] == [8000, 12002]
    # ROS path: the batch holding the sample (8000: sent at _at(8003) + 0.2 ms) to the trip's reception.
    assert got["ros_ms"][0] == pytest.approx((_at(8000) + 2 * MS + 10_000 - _at(8003) - 200_000) / 1e6)
    assert got["goose_out_ms"] == pytest.approx([1.0, 1.0])
