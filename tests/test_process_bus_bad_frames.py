"""Bad SV frames on the process bus (issue 15.7): each is refused, dropped or blocks the relay with its
reason, and none makes a trip.

A healthy 1 pu stream (no fault) goes to an `sv_subscriber` and a quadrilateral relay behind it, on the
loopback interface; the frames are built here byte by byte from IEC 61850-9-2's tag table (an encoder
independent of iq_common.iec61850.sv). Into the stream the test puts: a gap of three samples, a duplicated
frame, frames of invalid quality, frames with the simulate bit, a confRev change, and truncated and
oversized frames between good ones. Expected: the subscriber counts one gap, one duplicate and the
malformed frames; the relay reports blocked with the gap's, the quality's and the confRev's reason and
re-arms after each; nothing ever trips.
"""

from __future__ import annotations

import json
import math
import struct
import time

import numpy as np
import pytest

from _procs import finish, start
from _ros import Spinner

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE = 4000
SV_ID = b"IQBAD_MU01"


def _tlv(tag: int, value: bytes) -> bytes:
    assert len(value) < 128  # short-form lengths are all a 9-2LE frame needs
    return bytes((tag, len(value))) + value


def sv_frame(smp_cnt: int, counts: np.ndarray, quality: int = 0, conf_rev: int = 1, simulate: bool = False) -> bytes:
    """One 9-2LE frame: Ethernet header, APPID 0x4000, Length, Reserved1 (bit 15: simulate), Reserved2,
    savPdu 0x60 {noASDU 0x80 = 1, seqASDU 0xA2 {ASDU 0x30 {svID 0x80, smpCnt 0x82, confRev 0x83,
    smpSynch 0x85, seqData 0x87: 8 x (INT32 value, 32-bit quality)}}}."""
    seq = b"".join(struct.pack(">iI", int(c), quality) for c in counts)
    asdu = _tlv(0x30, _tlv(0x80, SV_ID) + _tlv(0x82, struct.pack(">H", smp_cnt)) +
                _tlv(0x83, struct.pack(">I", conf_rev)) + _tlv(0x85, b"\x02") + _tlv(0x87, seq))
    pdu = _tlv(0x60, _tlv(0x80, b"\x01") + _tlv(0xA2, asdu))
    head = struct.pack(">HHHH", 0x4000, 8 + len(pdu), 0x8000 if simulate else 0, 0)
    return bytes.fromhex("010ccd040001") + bytes.fromhex("020000000bad") + b"\x88\xba" + head + pdu


def healthy_counts(k: int) -> np.ndarray:
    """1 pu phase voltages (220 kV) and a 300 A load, in 10 mV and 1 mA counts, IA IB IC IN UA UB UC UN."""
    w = 2 * math.pi * 50 * k / RATE
    shift = (0.0, -2 * math.pi / 3, 2 * math.pi / 3)
    ua = [220e3 / math.sqrt(3) * math.sqrt(2) * math.cos(w + s) * 100 for s in shift]
    ia = [300 * math.sqrt(2) * math.cos(w + s - 0.3) * 1000 for s in shift]
    return np.round(np.array(ia + [sum(ia)] + ua + [sum(ua)]))


def test_bad_frames_are_refused_or_block_the_relay_with_a_reason_and_never_trip(tmp_path) -> None:
    from iq_common import topics
    from iq_common.iec61850.link import RawLink
    from iq_msgs.msg import RelayState, StreamProgress, Trip

    with Spinner("bad_frames") as spin:  # on the session's own ROS domain (conftest)
        states = spin.collect("/relays/state", RelayState)
        trips = spin.collect("/relays/trips", Trip)
        test_trips = spin.collect("/relays/test_trips", Trip)
        # Transient local, as the nodes publish it: a relay says "ready" once, maybe before this subscription.
        progress = spin.collect("/bus1/stream_progress", StreamProgress, topics.EVENTS_QOS)
        remap = ["-r", "/bus1/sampled_values:=/bad/sampled_values"]
        sub = start("iq_relay.nodes.sv_subscriber", "--ros-args", "-p", 'sv_id:="IQBAD_MU01"', "-p",
                    "expect_subscribers:=1", *remap)
        relay = start("iq_relay.nodes.relay", "quad", "--ros-args", "-r", "__node:=quad", "-p", "relay_id:=quad",
                      "-p", "stall_timeout_s:=0.0", *remap)
        try:
            # Both announce ready: the relay before any data, the subscriber once the relay subscribes to it.
            spin.wait_for(lambda: {"quad", "sv_subscriber"} <= {m.consumer for m in progress}, 90, "both nodes ready")
            link = RawLink("lo", ethertypes=(0x88BA,))
            t0 = time.monotonic()
            k, sent = 0, 0
            n_total = int(1.8 * RATE)
            while k < n_total:
                due = t0 + k / RATE
                if due > time.monotonic():
                    time.sleep(max(due - time.monotonic(), 0))
                frames = [sv_frame(k % RATE, healthy_counts(k), conf_rev=2 if k >= 6000 else 1,
                                   quality=1 if 4000 <= k < 4040 else 0, simulate=5000 <= k < 5020)]
                if k == 2000:
                    k += 3  # a gap: three samples never sent
                    continue
                if k == 3000:
                    frames.append(frames[0])  # a duplicate
                if k in (3500, 3501):
                    frames.append(frames[0][:40])  # truncated (beside the good frame)
                if k == 3600:
                    frames.append(frames[0] + bytes(30))  # longer than its Length says
                for f in frames:
                    link.send(f)
                    sent += 1
                k += 1
            link.close()
            time.sleep(1.0)
        finally:
            for p in (relay, sub):
                p.terminate()
        rc_sub, out_sub, err_sub = finish(sub)
        rc_relay, _, err_relay = finish(relay)
    assert rc_sub == rc_relay == 130, err_sub[-2000:] + err_relay[-2000:]  # stopped by SIGTERM, cleanly
    stats = next(json.loads(line)["sv_subscriber"] for line in out_sub.splitlines()
                 if line.startswith('{"sv_subscriber"'))
    assert stats["gaps"] == 1 and stats["duplicates"] == 1 and stats["refused"] == 3, stats
    reasons = {s.blocked_reason.split(":")[0] for s in states if s.blocked}
    assert {"gap", "quality invalid", "stream reconfigured"} <= reasons, reasons
    assert not states[-1].blocked  # re-armed after the last fault
    assert trips == [] and test_trips == []
    assert "SV frame refused (malformed)" in err_sub
