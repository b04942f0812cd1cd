"""The process bus on the wire: captures (iq_common.iec61850.pcap), tshark as the independent decoder,
and raw links (iq_common.iec61850.link) over a veth pair in a network namespace of the test's own.

tshark (Wireshark's sv and goose dissectors; the Debian package `tshark`, which `scripts/setup
--test-tools` installs) reads a pcapng written by PcapngWriter, and every field it shows must be what
was encoded: svID, smpCnt, confRev, smpSynch, each value and quality of seqData, the Simulate bit, the
VLAN tag; GOOSE's gocbRef, timeAllowedtoLive, datSet, goID, t, stNum, sqNum, simulation, confRev,
ndsCom, numDatSetEntries and each allData value.

The raw-link test opens its sockets inside the namespace by switching the test's own thread into it
(setns(2) on /run/netns/NAME, via ctypes) just for the constructor and back: a packet socket belongs to
the namespace it was opened in for its whole life, so the test then sends, receives and asserts in
one process, without a helper script run under `ip netns exec`.
"""

from __future__ import annotations

import calendar
import ctypes
import json
import os
import select
import shutil
import signal
import struct
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _procs import ip as _ip, netns_up
from iq_common.errors import LabError
from iq_common.iec61850 import sv
from iq_common.iec61850.goose import (Array, BitString, GooseConfig, GooseEncoder, Structure, Unsigned, UtcTime,
                                      quality_bit_string)
from iq_common.iec61850.link import RawLink, RawLinkError
from iq_common.iec61850.pcap import (CaptureError, CapturedFrame, CaptureTruncatedWarning, PcapngWriter,
                                     read_frames)
from iq_common.iec61850.sv import SvConfig, SvEncoder

ROOT = Path(__file__).resolve().parents[1]
SRC_MAC = "02:00:00:00:00:01"
T0_NS = 1_700_000_000_123_456_789


def _tshark() -> str:
    exe = shutil.which("tshark")
    if exe is None:
        pytest.fail("tshark not found on PATH: install the Debian package `tshark` (scripts/setup --test-tools does)")
    return exe


def _tshark_packets(path: Path) -> list[dict]:
    done = subprocess.run([_tshark(), "-r", str(path), "-T", "json", "--no-duplicate-keys",
                           "-o", "sv.decode_data_as_phsmeas:TRUE"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return [p["_source"]["layers"] for p in json.loads(done.stdout)]


def _list(x: object) -> list:
    """tshark's --no-duplicate-keys gives a list where a key repeats, the bare value where it does not."""
    return x if isinstance(x, list) else [x]


def _tshark_time_ns(text: str) -> int:
    """'Nov 14, 2023 22:13:20.123456776 UTC' as ns since 1970."""
    date, fraction = " ".join(text.split()).removesuffix(" UTC").rsplit(".", 1)
    seconds = calendar.timegm(datetime.strptime(date, "%b %d, %Y %H:%M:%S").timetuple())
    return seconds * 1_000_000_000 + int(fraction.ljust(9, "0")[:9])


# Captures

def _frames(n: int) -> list[bytes]:
    encoder = SvEncoder(SvConfig(sv_id="IQLAB_MU0101", src_mac=SRC_MAC))
    return [encoder.encode(k, np.full((1, 8), k, np.int32), np.zeros((1, 8), np.uint32)) for k in range(n)]


def test_pcapng_round_trip_with_two_interfaces(tmp_path: Path) -> None:
    frames = _frames(5)
    written = [CapturedFrame(T0_NS + 250_000 * k, f, "iqa" if k % 2 else "iqb") for k, f in enumerate(frames)]
    written.append(CapturedFrame(T0_NS, b"\x01" * 61, "iqa"))  # a length that needs padding to 32 bits
    with PcapngWriter(tmp_path / "two.pcapng") as writer:
        for t_ns, frame, interface in written:
            writer.write(frame, t_ns, interface)
    assert list(read_frames(tmp_path / "two.pcapng")) == written
    data = (tmp_path / "two.pcapng").read_bytes()
    assert data[:4] == b"\x0a\x0d\x0d\x0a" and data.count(b"\x09\x00\x01\x00\x09") == 2  # if_tsresol 9, once each
    with pytest.raises(CaptureError, match="closed"):
        writer.write(frames[0], T0_NS)


def _block(order: str, kind: int, body: bytes) -> bytes:
    body += bytes(-len(body) % 4)
    return struct.pack(order + "II", kind, 12 + len(body)) + body + struct.pack(order + "I", 12 + len(body))


def _opt(order: str, code: int, value: bytes) -> bytes:
    return struct.pack(order + "HH", code, len(value)) + value + bytes(-len(value) % 4)


def test_pcapng_of_either_byte_order_any_resolution_and_simple_packets(tmp_path: Path) -> None:
    # Hand-built (not with the writer): a big-endian section whose interfaces count in µs (no if_tsresol),
    # in 2^-10 s with an offset of 100 s, and a little-endian second section with one Simple Packet Block.
    frames = _frames(4)
    be = ">"
    data = _block(be, 0x0A0D0D0A, struct.pack(">IHHq", 0x1A2B3C4D, 1, 0, -1))
    data += _block(be, 1, struct.pack(">HHI", 1, 0, 0) + _opt(be, 2, b"mu0") + _opt(be, 0, b""))
    data += _block(be, 1, struct.pack(">HHI", 1, 0, 0) + _opt(be, 9, b"\x8a") + _opt(be, 14, struct.pack(">q", 100))
                   + _opt(be, 0, b""))
    us = 1_700_000_000_123_456
    data += _block(be, 6, struct.pack(">IIIII", 0, us >> 32, us & 0xFFFFFFFF, len(frames[0]), len(frames[0])) + frames[0])
    data += _block(be, 6, struct.pack(">IIIII", 1, 0, 1536, len(frames[1]), len(frames[1])) + frames[1])  # 1.5 s
    data += _block(be, 4, b"\x00\x01\x00\x00")  # a block of another type (name resolution): skipped
    le = "<"
    data += _block(le, 0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1))
    data += _block(le, 1, struct.pack("<HHI", 1, 0, 0))
    data += _block(le, 3, struct.pack("<I", len(frames[2])) + frames[2])
    (tmp_path / "mixed.pcapng").write_bytes(data)
    assert list(read_frames(tmp_path / "mixed.pcapng")) == [
        (us * 1000, frames[0], "mu0"), (101_500_000_000, frames[1], "if1"), (None, frames[2], "if0")]


@pytest.mark.parametrize("order, magic, per_s", [("<", 0xA1B2C3D4, 10 ** 6), (">", 0xA1B23C4D, 10 ** 9)])
def test_classic_pcap_in_micro_and_nanoseconds_either_byte_order(tmp_path: Path, order: str, magic: int,
                                                                 per_s: int) -> None:
    frames = _frames(3)
    data = struct.pack(order + "IHHiIII", magic, 2, 4, 0, 0, 65535, 1)
    for k, f in enumerate(frames):
        data += struct.pack(order + "IIII", 1_700_000_000 + k, per_s // 4, len(f), len(f)) + f
    (tmp_path / "classic.pcap").write_bytes(data)
    assert list(read_frames(tmp_path / "classic.pcap")) == [
        ((1_700_000_000 + k) * 10 ** 9 + 250_000_000, f, "if0") for k, f in enumerate(frames)]


def test_a_truncated_last_block_warns_once_and_keeps_every_frame_before_it(tmp_path: Path) -> None:
    frames = _frames(4)
    with PcapngWriter(tmp_path / "whole.pcapng") as writer:
        for k, f in enumerate(frames):
            writer.write(f, T0_NS + k, "eth0")
    data = (tmp_path / "whole.pcapng").read_bytes()
    last = len(data) - (12 + 20 + len(frames[-1]))
    for cut in range(last + 1, len(data)):
        (tmp_path / "cut.pcapng").write_bytes(data[:cut])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got = list(read_frames(tmp_path / "cut.pcapng"))
        assert [g.frame for g in got] == frames[:3], cut
        assert len(caught) == 1 and caught[0].category is CaptureTruncatedWarning, cut
        assert "truncated" in str(caught[0].message) and "3 frames read" in str(caught[0].message)
    messages: list[str] = []
    (tmp_path / "flip.pcapng").write_bytes(data[:-4] + bytes((data[-4] ^ 4,)) + data[-3:])  # the closing length
    assert len(list(read_frames(tmp_path / "flip.pcapng", on_warning=messages.append))) == 3
    assert len(messages) == 1 and "damaged block" in messages[0]


@pytest.mark.parametrize("content", [b"", b"not a capture at all", b"\xd4\xc3\xb2", bytes(64)])
def test_a_file_that_is_no_capture_is_refused_naming_it(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "notes.txt"
    path.write_bytes(content)
    with pytest.raises(CaptureError, match="notes.txt: neither a pcapng nor a pcap") as info:
        list(read_frames(path))
    assert isinstance(info.value, LabError)
    with pytest.raises(CaptureError, match="missing.pcapng: cannot read"):
        list(read_frames(tmp_path / "missing.pcapng"))


def test_packets_of_a_non_ethernet_interface_are_skipped_with_one_warning(tmp_path: Path) -> None:
    le = "<"
    data = _block(le, 0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1))
    data += _block(le, 1, struct.pack("<HHI", 113, 0, 0))  # Linux cooked capture
    data += _block(le, 1, struct.pack("<HHI", 1, 0, 0))
    for index in (0, 1, 0):
        data += _block(le, 6, struct.pack("<IIIII", index, 0, 5, 3, 3) + b"abc")
    (tmp_path / "sll.pcapng").write_bytes(data)
    messages: list[str] = []
    assert list(read_frames(tmp_path / "sll.pcapng", on_warning=messages.append)) == [(5000, b"abc", "if1")]
    assert len(messages) == 1 and "link type 113" in messages[0]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=5),
       st.floats(0.0, 1.0))
def test_a_damaged_capture_reads_to_an_end_with_capture_errors_only(tmp_path_factory: pytest.TempPathFactory,
                                                                    flips: list[tuple[float, int]], keep: float) -> None:
    # Bytes flipped anywhere (block types, lengths, options, the byte-order magic) and the file cut: reading
    # ends, never yields more frames than were written, and fails, if at all, as a CaptureError.
    path = tmp_path_factory.mktemp("damaged") / "d.pcapng"
    frames = _frames(6)
    with PcapngWriter(path) as writer:
        for k, f in enumerate(frames):
            writer.write(f, T0_NS + k, f"eth{k % 2}")
    data = bytearray(path.read_bytes())
    for where, mask in flips:
        data[int(where * len(data))] ^= mask
    path.write_bytes(bytes(data[:max(4, int(keep * len(data)))]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureTruncatedWarning)
        try:
            got = list(read_frames(path))
        except CaptureError:
            return
    assert len(got) <= len(frames)


WRITER = """
import sys, time
sys.path.insert(0, sys.argv[2])
from iq_common.iec61850.pcap import PcapngWriter
w = PcapngWriter(sys.argv[1])
k = 0
while True:
    w.write(bytes([k % 256]) * (60 + k % 40), 1_700_000_000_000_000_000 + k, "eth%d" % (k % 3))
    k += 1
    if k == 200:
        print("ready", flush=True)
"""


def test_a_killed_writer_leaves_a_file_readable_to_its_last_whole_block(tmp_path: Path) -> None:
    path = tmp_path / "killed.pcapng"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(ROOT / "ros_ws/src/iq_common")],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    messages: list[str] = []
    got = list(read_frames(path, on_warning=messages.append))
    assert len(got) >= 200 and len(messages) <= 1
    for k, (t_ns, frame, interface) in enumerate(got):
        assert (t_ns, frame, interface) == (1_700_000_000_000_000_000 + k, bytes([k % 256]) * (60 + k % 40),
                                            f"eth{k % 3}")


# tshark, the independent decoder

SV_STREAMS = [  # (config, simulation)
    (SvConfig(sv_id="IQLAB_MU0101", src_mac=SRC_MAC, app_id=0x4000, conf_rev=1, smp_synch=0), False),
    (SvConfig(sv_id="IQLAB_MU0102", src_mac=SRC_MAC, app_id=0x4001, dst_mac="01:0C:CD:04:00:02", conf_rev=7,
              smp_synch=1, vlan_id=5, vlan_priority=4), True),
    (SvConfig(sv_id="IQLAB_MU0103", src_mac="02:00:00:00:00:03", app_id=0x7FFF, conf_rev=0xFFFFFFFF, smp_synch=2,
              profile="61869-9", vlan_id=0, vlan_priority=6), False),
    (SvConfig(sv_id="IQLAB_MU0104", src_mac=SRC_MAC, profile="61869-9", smp_synch=2), True),
]
QUALITIES = [0, sv.VALIDITY_INVALID, sv.VALIDITY_QUESTIONABLE | sv.OVERFLOW, sv.OUT_OF_RANGE | sv.BAD_REFERENCE,
             sv.OSCILLATORY | sv.FAILURE, sv.OLD_DATA | sv.INCONSISTENT, sv.INACCURATE | sv.SOURCE_SUBSTITUTED,
             sv.TEST | sv.OPERATOR_BLOCKED | sv.DERIVED]
TSHARK_QUALITY_BITS = {"overflow": sv.OVERFLOW, "outofrange": sv.OUT_OF_RANGE, "badreference": sv.BAD_REFERENCE,
                       "oscillatory": sv.OSCILLATORY, "failure": sv.FAILURE, "olddata": sv.OLD_DATA,
                       "inconsistent": sv.INCONSISTENT, "inaccurate": sv.INACCURATE, "test": sv.TEST,
                       "operatorblocked": sv.OPERATOR_BLOCKED, "derived": sv.DERIVED}


def _sv_capture(path: Path) -> list[tuple[SvConfig, bool, int, np.ndarray, np.ndarray, int]]:
    """Frames of every stream, smpCnt running through its wrap; what each frame carries."""
    rng = np.random.default_rng(61850)
    sent = []
    with PcapngWriter(path) as writer:
        for s, (cfg, simulation) in enumerate(SV_STREAMS):
            encoder = SvEncoder(cfg)
            n = cfg.asdus_per_frame
            assert cfg.smp_rate is not None
            for k in range(6):
                first = (cfg.smp_rate - 4 + k * n) % cfg.smp_rate
                v = rng.normal(0.0, 1.5e5, (n, 3))
                i = rng.normal(0.0, 2e3, (n, 3))
                values, _ = sv.to_counts(v, i)
                values[0, 0] = sv.INT32_MIN if k == 0 else values[0, 0]
                quality = np.array([np.roll(QUALITIES, k + a) for a in range(n)], dtype=np.uint32)
                t_ns = T0_NS + (s * 6 + k) * 250_000
                writer.write(encoder.encode(first, values, quality, simulation=simulation), t_ns, f"mu{s}")
                sent.append((cfg, simulation, first, values, quality, t_ns))
    return sent


def test_tshark_reads_every_sv_field_as_encoded(tmp_path: Path) -> None:
    sent = _sv_capture(tmp_path / "sv.pcapng")
    packets = _tshark_packets(tmp_path / "sv.pcapng")
    assert len(packets) == len(sent)
    wrapped = 0
    for layers, (cfg, simulation, first, values, quality, t_ns) in zip(packets, sent):
        assert "_ws.malformed" not in layers and "_ws.expert" not in json.dumps(layers), layers
        assert layers["frame"]["frame.time_epoch"] == f"{t_ns // 10 ** 9}.{t_ns % 10 ** 9:09d}"
        assert layers["frame"]["frame.protocols"].endswith(":sv")
        assert layers["eth"]["eth.dst"] == cfg.dst_mac.lower() and layers["eth"]["eth.src"] == cfg.src_mac
        if cfg.vlan_id is None:
            assert "vlan" not in layers
        else:
            assert (int(layers["vlan"]["vlan.id"]), int(layers["vlan"]["vlan.priority"])) == (cfg.vlan_id,
                                                                                              cfg.vlan_priority)
        layer = layers["sv"]
        assert int(layer["sv.appid"], 16) == cfg.app_id
        assert layer["sv.reserve1_tree"]["sv.reserve1.s_bit"] == ("1" if simulation else "0")
        pdu = layer["sv.savPdu_element"]
        asdus = _list(pdu["sv.seqASDU_tree"]["sv.ASDU_element"])
        assert int(pdu["sv.noASDU"]) == len(asdus) == cfg.asdus_per_frame
        for k, asdu in enumerate(asdus):
            assert asdu["sv.svID"] == cfg.sv_id
            assert int(asdu["sv.smpCnt"]) == (first + k) % {"9-2LE": 4000, "61869-9": 4800}[cfg.profile]
            wrapped += int(asdu["sv.smpCnt"]) == 0
            assert int(asdu["sv.confRev"]) == cfg.conf_rev and int(asdu["sv.smpSynch"]) == cfg.smp_synch
            for absent in ("sv.datSet", "sv.refrTm", "sv.smpRate", "sv.smpMod", "sv.gmidentity"):
                assert absent not in asdu
            meas = asdu["PhsMeas1"]
            assert [int(x) for x in meas["sv.meas_value"]] == values[k].tolist()
            assert [int(x, 16) for x in meas["sv.meas_quality"]] == quality[k].tolist()
            for bits, q in zip(meas["sv.meas_quality_tree"], quality[k].tolist()):
                assert int(bits["sv.meas_quality.validity"], 16) == q & sv.VALIDITY_MASK
                assert int(bits["sv.meas_quality.source"], 16) == bool(q & sv.SOURCE_SUBSTITUTED)  # shown shifted
                for name, bit in TSHARK_QUALITY_BITS.items():
                    assert bits[f"sv.meas_quality.{name}"] == ("1" if q & bit else "0"), name
    assert wrapped == len(SV_STREAMS)  # each stream's smpCnt went through 0 once


GOOSE_VALUES = (True, False, 0, -1, 127, -129, 2_147_483_647, -2_147_483_648, Unsigned(0), Unsigned(2_147_483_647),
                quality_bit_string(sv.VALIDITY_QUESTIONABLE | sv.TEST), BitString(0b101, 3),
                UtcTime(T0_NS + 500_000_000), 1.5, -0.15625, "IQRELAY1 trip", b"\x00\xff\x10",
                Structure((True, BitString(0, 13), UtcTime(T0_NS))), Array((1, 2, 3)))


def _tshark_goose_value(d: dict) -> object:
    if "goose.boolean" in d:
        return d["goose.boolean"] == "1"
    if "goose.integer" in d:
        return int(d["goose.integer"])
    if "goose.unsigned" in d:
        return Unsigned(int(d["goose.unsigned"]))  # Wireshark shows it as INT32: the test keeps below 2^31
    if "goose.bit_string" in d:
        raw = bytes.fromhex(d["goose.bit_string"].replace(":", ""))
        n_bits = 8 * len(raw) - int(d["ber.bitstring.padding"])
        return BitString(sum(1 << i for i in range(n_bits) if raw[i // 8] & 0x80 >> i % 8), n_bits)
    if "goose.utc_time" in d:
        return ("utc", _tshark_time_ns(d["goose.utc_time"]))
    if "goose.float_value" in d:
        return float(d["goose.float_value"])
    if "goose.visible_string" in d:
        return d["goose.visible_string"]
    if "goose.octet_string" in d:
        return bytes.fromhex(d["goose.octet_string"].replace(":", ""))
    for kind, cls in (("structure", Structure), ("array", Array)):
        if f"goose.{kind}" in d:
            return cls(tuple(_tshark_goose_value(e) for e in _list(d[f"goose.{kind}_tree"]["goose.Data_tree"])))
    raise AssertionError(f"tshark shows an element this test does not read: {d}")


def _comparable(value: object) -> object:
    """UtcTime as tshark shows it (the time, to the ns; the quality octet is not shown)."""
    if isinstance(value, UtcTime):
        return ("utc", value.t_ns)
    if isinstance(value, Structure | Array):
        return type(value)(tuple(_comparable(v) for v in value.items))
    return value


def test_tshark_reads_every_goose_field_as_encoded(tmp_path: Path) -> None:
    blocks = [GooseConfig(gocb_ref="IQRELAY1LD0/LLN0$GO$gcbTrip", dat_set="IQRELAY1LD0/LLN0$dsTrip",
                          go_id="IQRELAY1_TRIP", app_id=0x0001, src_mac=SRC_MAC, conf_rev=3, vlan_id=0,
                          vlan_priority=6),
              GooseConfig(gocb_ref="IQRELAY2LD0/LLN0$GO$gcbTrip", dat_set="IQRELAY2LD0/LLN0$dsTrip",
                          app_id=0x3FFF, dst_mac="01:0C:CD:01:01:FF", src_mac="02:00:00:00:00:02", conf_rev=1 << 31,
                          nds_com=True)]
    # (block, stNum, sqNum, t, TAL, test) of a change and its first repeats, then a heartbeat
    messages = [(0, 1, 0, T0_NS, 4.0, False), (0, 1, 1, T0_NS, 8.0, False), (0, 2, 0, T0_NS + 7_000_000, 4.0, True),
                (1, 4_294_967_295, 4_294_967_295, T0_NS + 1, 2000.0, False)]
    encoders = [GooseEncoder(b) for b in blocks]
    with PcapngWriter(tmp_path / "goose.pcapng") as writer:
        for n, (b, st_num, sq_num, t_ns, tal, test) in enumerate(messages):
            writer.write(encoders[b].encode(st_num, sq_num, t_ns, tal, GOOSE_VALUES, test=test), T0_NS + n, "relay")
    packets = _tshark_packets(tmp_path / "goose.pcapng")
    assert len(packets) == len(messages)
    for layers, (b, st_num, sq_num, t_ns, tal, test) in zip(packets, messages):
        cfg = blocks[b]
        assert "_ws.malformed" not in layers and "_ws.expert" not in json.dumps(layers), layers
        assert layers["eth"]["eth.dst"] == cfg.dst_mac.lower() and layers["eth"]["eth.src"] == cfg.src_mac
        assert ("vlan" in layers) == (cfg.vlan_id is not None)
        layer = layers["goose"]
        assert int(layer["goose.appid"], 16) == cfg.app_id
        assert layer["goose.reserve1_tree"]["goose.reserve1.s_bit"] == ("1" if test else "0")
        pdu = layer["goose.goosePdu_element"]
        assert pdu["goose.gocbRef"] == cfg.gocb_ref and pdu["goose.datSet"] == cfg.dat_set
        assert pdu.get("goose.goID") == cfg.go_id
        assert int(pdu["goose.timeAllowedtoLive"]) == tal
        assert abs(_tshark_time_ns(pdu["goose.t"]) - t_ns) <= 30  # 2^-24 s steps, rounded to nearest
        assert (int(pdu["goose.stNum"]), int(pdu["goose.sqNum"])) == (st_num, sq_num)
        assert pdu["goose.simulation"] == ("1" if test else "0") and pdu["goose.ndsCom"] == ("1" if cfg.nds_com else "0")
        assert int(pdu["goose.confRev"]) % (1 << 32) == cfg.conf_rev  # Wireshark shows confRev as INT32
        assert int(pdu["goose.numDatSetEntries"]) == len(GOOSE_VALUES)
        shown = [_tshark_goose_value(d) for d in _list(pdu["goose.allData_tree"]["goose.Data_tree"])]
        expected = [_comparable(v) for v in GOOSE_VALUES]
        for got, want in zip(shown, expected):
            if isinstance(want, tuple) and want[0] == "utc":
                assert isinstance(got, tuple) and abs(got[1] - want[1]) <= 30
            elif isinstance(want, Structure):
                assert isinstance(got, Structure) and got.items[:2] == want.items[:2]
                assert abs(got.items[2][1] - want.items[2][1]) <= 30
            else:
                assert got == want
        assert len(shown) == len(expected)


# Raw links over a veth pair in a namespace of the test's own

CLONE_NEWNET = 0x40000000




@contextmanager
def _in_netns(name: str) -> Iterator[None]:
    """This thread in network namespace `name` (sockets opened meanwhile stay there), then back in its own."""
    libc = ctypes.CDLL(None, use_errno=True)
    home = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    there = os.open(f"/run/netns/{name}", os.O_RDONLY)
    try:
        if libc.setns(there, CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), f"setns into {name}")
        try:
            yield
        finally:
            if libc.setns(home, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), "setns back into the test's own namespace")
    finally:
        os.close(home)
        os.close(there)


class Veth:
    """A namespace holding both ends of a veth pair, up (names carry the pid: sessions at once do not meet)."""

    def __init__(self) -> None:
        pid = os.getpid()
        self.ns, self.a, self.b = f"iqpbus{pid}", f"iqpa{pid}", f"iqpb{pid}"

    def up(self) -> None:
        for step in [("netns", "add", self.ns),
                     ("-n", self.ns, "link", "add", self.a, "type", "veth", "peer", "name", self.b),
                     ("-n", self.ns, "link", "set", self.a, "up"), ("-n", self.ns, "link", "set", self.b, "up")]:
            done = _ip(*step)
            assert done.returncode == 0, f"ip {' '.join(step)}: {done.stderr.strip()}"

    def down(self) -> None:
        _ip("netns", "del", self.ns)  # takes the pair with it


@pytest.fixture
def veth() -> Iterator[Veth]:
    yield from netns_up(Veth())


def _received(link: RawLink, quiet_s: float = 0.3) -> list[tuple[int, bytes]]:
    out = []
    while (got := link.recv(quiet_s)) is not None:
        out.append(got)
    return out


def _with_tag(frame: bytes, vid: int, priority: int) -> bytes:
    return frame[:12] + struct.pack(">HH", 0x8100, priority << 13 | vid) + frame[12:]


def test_frames_cross_a_veth_pair_with_kernel_timestamps_and_only_the_selected_ethertypes(
        veth: Veth, tmp_path: Path) -> None:
    with _in_netns(veth.ns):
        sender, receiver = RawLink(veth.a), RawLink(veth.b)
        sv_only = RawLink(veth.b, ethertypes=(0x88BA,))
        wire = RawLink(veth.a, outgoing=True)  # a capture of what leaves a
    links = (sender, receiver, sv_only, wire)
    try:
        assert receiver.mac != sender.mac and len(sender.mac) == 17
        le = SvEncoder(SvConfig(sv_id="IQLAB_MU0101", src_mac=sender.mac))
        two = SvEncoder(SvConfig(sv_id="IQLAB_MU0102", src_mac=sender.mac, profile="61869-9", vlan_id=5))
        trip = GooseEncoder(GooseConfig(gocb_ref="IQRELAY1LD0/LLN0$GO$gcbTrip", dat_set="IQRELAY1LD0/LLN0$dsTrip",
                                        src_mac=sender.mac, vlan_id=0, vlan_priority=6))
        selected, noise = [], []
        for k in range(20):
            selected.append(le.encode(k, np.full((1, 8), k, np.int32), np.zeros((1, 8), np.uint32)))
            selected.append(two.encode(2 * k, np.full((2, 8), -k, np.int32), np.full((2, 8), sv.TEST, np.uint32)))
            selected.append(trip.encode(1, k, T0_NS, 8.0, [k % 2 == 0, Unsigned(k)]))
        ptp = bytes.fromhex("011b19000000") + bytes.fromhex(sender.mac.replace(":", "")) + b"\x88\xf7" + bytes(44)
        ipv4 = bytes.fromhex("ffffffffffff") + bytes.fromhex(sender.mac.replace(":", "")) + b"\x08\x00" + bytes(46)
        gse_management = selected[2][:12] + b"\x88\xb9" + selected[2][14:]
        noise = [ptp, ipv4, _with_tag(ipv4, 5, 4), gse_management]
        # The kernel's filter keeps other traffic away from the process: noise alone never wakes a reader.
        for frame in noise:
            sender.send(frame)
        assert select.select([receiver, sv_only], [], [], 0.2)[0] == []
        before = time.time_ns()
        for k, frame in enumerate(selected):
            sender.send(frame)
            if k % 5 == 0:
                sender.send(noise[k % len(noise)])
        got = _received(receiver)
        after = time.time_ns()
        assert [f for _, f in got] == selected  # in order, tags put back, nothing else
        stamps = [t for t, _ in got]
        assert before <= stamps[0] and stamps[-1] <= after and stamps == sorted(stamps)
        assert [f for _, f in _received(sv_only, 0.05)] == [f for f in selected if f[12:14] == b"\x88\xba"
                                                              or f[16:18] == b"\x88\xba"]
        assert [f for _, f in _received(wire, 0.05)] == selected  # the sender's own frames, as sent
        assert sender.recv(0.05) is None  # a link does not hear itself

        # A capture of what was received reads back the same, and tshark finds the SV and GOOSE in it.
        with PcapngWriter(tmp_path / "veth.pcapng") as writer:
            for t_ns, frame in got:
                writer.write(frame, t_ns, veth.b)
        assert list(read_frames(tmp_path / "veth.pcapng")) == [(t, f, veth.b) for t, f in got]
        protocols = [p["frame"]["frame.protocols"] for p in _tshark_packets(tmp_path / "veth.pcapng")]
        assert sum(p.endswith(":sv") for p in protocols) == 40 and sum(p.endswith(":goose") for p in protocols) == 20
    finally:
        for link in links:
            link.close()
    with pytest.raises(RawLinkError, match="closed"):
        sender.send(selected[0])


def test_a_raw_link_says_what_is_wrong_in_one_line() -> None:
    with pytest.raises(RawLinkError, match=f"no network interface 'iqnone{os.getpid()}'") as info:
        RawLink(f"iqnone{os.getpid()}")
    assert isinstance(info.value, LabError) and "\n" not in str(info.value)
    with pytest.raises(RawLinkError, match="EtherTypes"):
        RawLink("lo", ethertypes=(0x8100,))
    with pytest.raises(RawLinkError, match="EtherTypes"):
        RawLink("lo", ethertypes=())
    # Without CAP_NET_RAW (dropped from every set of a child process): refused, and the reason given.
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("setpriv (util-linux) is not installed: the permission case is not tried")
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from iq_common.iec61850.link import RawLink, RawLinkError\n"
            "try:\n    RawLink('lo')\nexcept RawLinkError as e:\n    print(e)")
    done = subprocess.run([setpriv, "--inh-caps=-net_raw", "--ambient-caps=-net_raw", "--bounding-set=-net_raw",
                           sys.executable, "-c", code, str(ROOT / "ros_ws/src/iq_common")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "raw sockets are not permitted here (opening lo needs CAP_NET_RAW, e.g. root)"
