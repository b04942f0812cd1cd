"""IEC 61850-8-1 GOOSE on the wire: configuration, encoder, decoder, and the retransmission schedule.

Frame (8-1 Annex A's IECGoosePdu, BER with one-octet context tags):

    Ethernet header, EtherType 0x88B8, APPID, Length, Reserved1 (bit 15: Simulate), Reserved2
    goosePdu 0x61 { gocbRef 0x80, timeAllowedtoLive 0x81, datSet 0x82, [goID 0x83], t 0x84 UtcTime,
                    stNum 0x85, sqNum 0x86, simulation 0x87 BOOLEAN (Ed.1: test), confRev 0x88,
                    ndsCom 0x89 BOOLEAN, numDatSetEntries 0x8A, allData 0xAB { Data ... }, [security 0x8C] }

allData holds MMS Data (ISO 9506-2), one element a data-set member:

    array 0xA1, structure 0xA2, boolean 0x83, bit-string 0x84, integer 0x85, unsigned 0x86,
    floating-point 0x87, octet-string 0x89, visible-string 0x8A, utc-time 0x91

as Python values: bool, int (integer), `Unsigned`, float (floating-point, sent as IEEE 754 single, 32
bits, the FLOAT32 of IEC 61850), str (visible-string), bytes (octet-string), `BitString`, `UtcTime`,
`Structure`, `Array`; other MMS types in a foreign frame (generalized-time, binary-time, bcd,
booleanArray, objId, MMSString) come out as `RawData` and are re-encoded unchanged. Integers are minimal
two's complement (X.690 8.3.2); the decoder also reads the non-minimal forms some stacks send.

UtcTime (8-1 8.1.3.7): 4 octets of seconds since 1970-01-01 00:00 UTC, 3 octets of binary fraction of
the second (2^-24 s, about 60 ns; rounded to nearest), one octet of time quality: LeapSecondsKnown (bit
7), ClockFailure (6), ClockNotSynchronized (5), TimeAccuracy (bits 4..0: how many bits of the fraction
are right; 31 unspecified). The lab sends `DEFAULT_TIME_QUALITY`: an accuracy of 10 bits (2^-10 s, about
1 ms, IEC 61850-5's time class T1), because the times are the host's clock (or the sample stamps, on
that clock) read in user space: claiming more would be claiming a PTP-disciplined hardware stamp the lab
does not have; ClockNotSynchronized set, because the lab does not know whether the host's clock is
disciplined (a node that does know clears it); LeapSecondsKnown set, the seconds being POSIX time as
the kernel keeps it in UTC.

The test flag of `encode` sets both the PDU's simulation field and Reserved1's Simulate bit (Ed.2
wants them equal: Wireshark flags a frame with the bit set and the field clear).

Own codec, no open61850 or scapy: the SV side needs fixed templates patched in place to reach 4000
frames/s from Python (see iq_common.iec61850.sv), GOOSE shares its BER and frame code, and an own codec
keeps the product free of extra dependencies. tshark is the independent decoder of the tests.

`RetransmitSchedule` holds the IEC 61850-8-1 retransmission rule as pure logic over the caller's
clock: a message at once on a change, repeats after first_ms, then each interval times factor, capped
at the heartbeat; each message announces timeAllowedToLive = 2 x the interval until the next one.
IEC 61850-8-1 leaves the intervals and TAL to the implementation (it only says the subscriber waits
TAL for the next message); a factor of two is the usual choice: a repeat may be late by up to one
whole interval before the subscriber declares the publisher lost.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from iq_common.errors import LabError
from iq_common.iec61850 import _ber, _frame

__all__ = ["GooseConfigError", "GooseEncodeError", "GooseDecodeError", "GooseConfig", "GooseEncoder",
           "GooseMessage", "decode_goose", "Unsigned", "BitString", "UtcTime", "Structure", "Array", "RawData",
           "Data", "quality_bit_string", "quality_from_bit_string", "RetransmitSchedule", "DEFAULT_GOOSE_DST_MAC",
           "DEFAULT_TIME_QUALITY", "LEAP_SECONDS_KNOWN", "CLOCK_FAILURE", "CLOCK_NOT_SYNCHRONIZED",
           "TIME_ACCURACY_MASK", "TIME_ACCURACY_UNSPECIFIED", "QUALITY_BITS"]


class GooseConfigError(LabError, ValueError):
    """A GOOSE control block configuration that no frame can carry."""


class GooseEncodeError(LabError, ValueError):
    """Values handed to the encoder that GOOSE cannot carry."""


class GooseDecodeError(LabError, ValueError):
    """Bytes that are not a valid IEC 61850-8-1 GOOSE frame."""


DEFAULT_GOOSE_DST_MAC = "01:0C:CD:01:00:01"  # IEC 61850-8-1 multicast range 01-0C-CD-01-00-00 .. 01-0C-CD-01-01-FF
LEAP_SECONDS_KNOWN = 0x80
CLOCK_FAILURE = 0x40
CLOCK_NOT_SYNCHRONIZED = 0x20
TIME_ACCURACY_MASK = 0x1F
TIME_ACCURACY_UNSPECIFIED = 0x1F
DEFAULT_TIME_QUALITY = LEAP_SECONDS_KNOWN | CLOCK_NOT_SYNCHRONIZED | 10  # see the module docstring
QUALITY_BITS = 13  # IEC 61850-7-3 Quality as 8-1 sends it: validity (2), detailQual (8), source, test, opBlk
_MAX_REF = 129  # gocbRef, datSet, goID: VisibleString129
_U32_MAX = (1 << 32) - 1
_MAX_DEPTH = 8  # structures within structures in a foreign data set; deeper is refused


@dataclass(frozen=True)
class Unsigned:
    """An MMS unsigned (tag 0x86); a plain int is sent as a signed integer (0x85)."""

    value: int


@dataclass(frozen=True)
class BitString:
    """An MMS bit-string of n_bits bits: bit i of `value` (1 << i) is the string's bit i, which BER puts
    at mask 0x80 >> (i % 8) of octet i // 8 (bit 0 first)."""

    value: int
    n_bits: int


@dataclass(frozen=True)
class UtcTime:
    """An MMS utc-time (0x91): nanoseconds since 1970 UTC and the time-quality octet."""

    t_ns: int
    quality: int = DEFAULT_TIME_QUALITY


@dataclass(frozen=True)
class Structure:
    items: tuple[Data, ...]


@dataclass(frozen=True)
class Array:
    items: tuple[Data, ...]


@dataclass(frozen=True)
class RawData:
    """An MMS Data element of a type this codec does not interpret: its tag and content, kept as sent."""

    tag: int
    content: bytes


Data = bool | int | float | str | bytes | Unsigned | BitString | UtcTime | Structure | Array | RawData

_RAW_TAGS = {0x8B: "generalized-time", 0x8C: "binary-time", 0x8D: "bcd", 0x8E: "booleanArray", 0x8F: "objId",
             0x90: "mMSString"}


def quality_bit_string(quality: int) -> BitString:
    """The lab's quality word (iq_msgs/SampledValues' layout, validity as the number 0..3 in bits 1..0)
    as the 13-bit bit-string 8-1 sends: the validity enum is written most significant bit first (bit
    string "01" is invalid, "11" questionable), the detail, source, test and operatorBlocked bits keep
    their numbers 2..12."""
    validity = quality & 0b11
    return BitString(((validity >> 1) | ((validity & 1) << 1)) | (quality & 0x1FFC), QUALITY_BITS)


def quality_from_bit_string(bits: BitString) -> int:
    """The inverse of quality_bit_string (bits past 12 ignored)."""
    v = bits.value
    return ((v >> 1) & 1) | ((v & 1) << 1) | (v & 0x1FFC)


def _check_ref(text: object, what: str) -> str:
    if not isinstance(text, str) or not 1 <= len(text) <= _MAX_REF or not _ber.is_visible(text):
        raise GooseConfigError(f"{what} {text!r} must be 1 to {_MAX_REF} visible ASCII characters")
    return text


def _check_int(value: object, lo: int, hi: int, what: str, error: type[Exception] = GooseConfigError) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise error(f"{what} {value!r} is not an integer in {lo}..{hi}")
    return value


@dataclass(frozen=True, kw_only=True)
class GooseConfig:
    """One GOOSE control block as its publisher sends it. Checked when made (GooseConfigError, one line)."""

    gocb_ref: str  # e.g. "IQRELAY1LD0/LLN0$GO$gcbTrip"
    dat_set: str  # e.g. "IQRELAY1LD0/LLN0$dsTrip"
    src_mac: str
    go_id: str | None = None  # None: left out of the PDU (subscribers then go by gocbRef)
    app_id: int = 0x0001  # IEC 61850-8-1: 0x0000..0x3FFF
    dst_mac: str = DEFAULT_GOOSE_DST_MAC
    conf_rev: int = 1
    vlan_id: int | None = None
    vlan_priority: int = 4  # IEC 61850-8-1 Annex C's default
    nds_com: bool = False  # needs commissioning
    time_quality: int = DEFAULT_TIME_QUALITY  # of t

    def __post_init__(self) -> None:
        _check_ref(self.gocb_ref, "gocbRef")
        _check_ref(self.dat_set, "datSet")
        if self.go_id is not None:
            _check_ref(self.go_id, "goID")
        _frame.mac_bytes(self.src_mac, "source MAC", GooseConfigError)
        if not _frame.mac_bytes(self.dst_mac, "destination MAC", GooseConfigError)[0] & 1:
            raise GooseConfigError(f"destination MAC {self.dst_mac} is not a multicast address (GOOSE goes to a "
                                   f"group, 01-0C-CD-01-xx-xx)")
        _check_int(self.app_id, 0, 0x3FFF, "GOOSE APPID")
        _check_int(self.conf_rev, 0, _U32_MAX, "confRev")
        if self.vlan_id is not None:
            _check_int(self.vlan_id, 0, 4095, "VLAN ID")
        _check_int(self.vlan_priority, 0, 7, "VLAN priority")
        _check_int(self.time_quality, 0, 255, "time quality")
        if not isinstance(self.nds_com, bool):
            raise GooseConfigError(f"ndsCom {self.nds_com!r} is not a bool")


def _boolean(value: bool) -> bytes:
    return b"\xff" if value else b"\x00"


def _encode_data(value: Data, depth: int = 0) -> bytes:
    if depth > _MAX_DEPTH:
        raise GooseEncodeError(f"data nested deeper than {_MAX_DEPTH} structures")
    if isinstance(value, bool):
        return _ber.tlv(0x83, _boolean(value))
    if isinstance(value, int):
        if not -(1 << 63) <= value < 1 << 63:
            raise GooseEncodeError(f"integer {value} does not fit INT64")
        return _ber.tlv(0x85, _ber.encode_signed(value))
    if isinstance(value, Unsigned):
        if not 0 <= value.value < 1 << 64:
            raise GooseEncodeError(f"unsigned {value.value} is not in 0..2^64-1")
        return _ber.tlv(0x86, _ber.encode_unsigned(value.value))
    if isinstance(value, float):
        return _ber.tlv(0x87, b"\x08" + struct.pack(">f", value))  # exponent width 8: IEEE 754 single
    if isinstance(value, str):
        if not _ber.is_visible(value):
            raise GooseEncodeError(f"{value!r} is not a VisibleString (ASCII 0x20..0x7E)")
        return _ber.tlv(0x8A, value.encode("ascii"))
    if isinstance(value, bytes):
        return _ber.tlv(0x89, value)
    if isinstance(value, BitString):
        if value.n_bits < 0 or not 0 <= value.value < 1 << value.n_bits:
            raise GooseEncodeError(f"bit-string value {value.value:#x} does not fit {value.n_bits} bits")
        n_octets = (value.n_bits + 7) // 8
        octets = bytearray(n_octets)
        for i in range(value.n_bits):
            if value.value >> i & 1:
                octets[i // 8] |= 0x80 >> (i % 8)
        return _ber.tlv(0x84, bytes((8 * n_octets - value.n_bits,)) + bytes(octets))
    if isinstance(value, UtcTime):
        return _ber.tlv(0x91, _utc(value.t_ns, value.quality))
    if isinstance(value, Structure | Array):
        return _ber.tlv(0xA2 if isinstance(value, Structure) else 0xA1,
                        b"".join(_encode_data(v, depth + 1) for v in value.items))
    if isinstance(value, RawData):
        if value.tag not in _RAW_TAGS:
            raise GooseEncodeError(f"RawData tag 0x{value.tag:02x} is not an MMS Data type kept raw")
        return _ber.tlv(value.tag, value.content)
    raise GooseEncodeError(f"{type(value).__name__} {value!r} is not a GOOSE data type")


def _utc(t_ns: int, quality: int) -> bytes:
    try:
        return _ber.encode_utc_time(t_ns, quality)
    except ValueError as exc:
        raise GooseEncodeError(str(exc)) from None


class GooseEncoder:
    """GOOSE frames of one control block."""

    def __init__(self, cfg: GooseConfig) -> None:
        self.cfg = cfg
        self._dst = _frame.mac_bytes(cfg.dst_mac, "", GooseConfigError)
        self._src = _frame.mac_bytes(cfg.src_mac, "", GooseConfigError)
        self._gocb_ref = _ber.tlv(0x80, cfg.gocb_ref.encode("ascii"))
        self._dat_set = _ber.tlv(0x82, cfg.dat_set.encode("ascii")) + (
            b"" if cfg.go_id is None else _ber.tlv(0x83, cfg.go_id.encode("ascii")))
        self._conf_rev = _ber.tlv(0x88, _ber.encode_unsigned(cfg.conf_rev)) + _ber.tlv(0x89, _boolean(cfg.nds_com))

    def encode(self, st_num: int, sq_num: int, t_ns: int, tal_ms: float, values: Sequence[Data],
               test: bool = False) -> bytes:
        """One frame: state number, sequence number, t (the time of the last change of state, ns since
        1970 UTC), timeAllowedToLive (rounded up to whole ms), the data set's values, the test
        (simulation) flag."""
        _check_int(st_num, 0, _U32_MAX, "stNum", GooseEncodeError)
        _check_int(sq_num, 0, _U32_MAX, "sqNum", GooseEncodeError)
        if not isinstance(tal_ms, int | float) or not 0 <= math.ceil(tal_ms) <= _U32_MAX:
            raise GooseEncodeError(f"timeAllowedToLive {tal_ms!r} ms is not in 0..2^32-1 ms")
        all_data = b"".join(_encode_data(v) for v in values)
        pdu = _ber.tlv(0x61, b"".join((
            self._gocb_ref,
            _ber.tlv(0x81, _ber.encode_unsigned(math.ceil(tal_ms))),
            self._dat_set,
            _ber.tlv(0x84, _utc(t_ns, self.cfg.time_quality)),
            _ber.tlv(0x85, _ber.encode_unsigned(st_num)),
            _ber.tlv(0x86, _ber.encode_unsigned(sq_num)),
            _ber.tlv(0x87, _boolean(test)),
            self._conf_rev,
            _ber.tlv(0x8A, _ber.encode_unsigned(len(values))),
            _ber.tlv(0xAB, all_data))))
        frame = bytearray(_frame.header(self._dst, self._src, self.cfg.vlan_id, self.cfg.vlan_priority,
                                        _frame.ETHERTYPE_GOOSE, self.cfg.app_id, len(pdu)) + pdu)
        if len(frame) > _frame.MAX_FRAME - 4:  # the FCS comes on top
            raise GooseEncodeError(f"frame of {len(frame)} bytes does not fit one Ethernet frame")
        if test:
            frame[len(frame) - len(pdu) - 4] |= 0x80  # Reserved1's Simulate bit
        return bytes(frame)


@dataclass(frozen=True)
class GooseMessage:
    """One GOOSE frame as received."""

    dst: str
    src: str
    vlan: tuple[int, int] | None  # (VID, priority)
    app_id: int
    gocb_ref: str
    tal_ms: int
    dat_set: str
    go_id: str | None
    t_ns: int
    st_num: int
    sq_num: int
    test: bool  # the PDU's simulation (Ed.1: test) field
    conf_rev: int
    nds_com: bool
    num_entries: int
    values: tuple[Data, ...]
    t_quality: int = DEFAULT_TIME_QUALITY
    simulation_bit: bool = False  # Reserved1's Simulate bit


def _decode_data(buf: bytes, pos: int, end: int, depth: int, where: str) -> tuple[Data, int]:
    tag, start, stop = _ber.read_tlv(buf, pos, end, GooseDecodeError, where)
    content = buf[start:stop]
    value: Data
    if tag in (0xA1, 0xA2):
        if depth >= _MAX_DEPTH:
            raise GooseDecodeError(f"{where}: data nested deeper than {_MAX_DEPTH} structures")
        items: list[Data] = []
        p = start
        while p < stop:
            item, p = _decode_data(buf, p, stop, depth + 1, where)
            items.append(item)
        value = Structure(tuple(items)) if tag == 0xA2 else Array(tuple(items))
    elif tag == 0x83:
        value = _ber.decode_boolean(content, GooseDecodeError, f"boolean of {where}")
    elif tag == 0x84:
        if not content or content[0] > 7 or (len(content) == 1 and content[0]):
            raise GooseDecodeError(f"bit-string of {where} has a bad unused-bits octet")
        n_bits = 8 * (len(content) - 1) - content[0]
        bits = int.from_bytes(content[1:], "big") >> content[0]  # bit 0 is the most significant
        value = BitString(int(f"{bits:0{n_bits}b}"[::-1], 2) if n_bits else 0, n_bits)
    elif tag == 0x85:
        value = _ber.decode_signed(content, GooseDecodeError, f"integer of {where}")
    elif tag == 0x86:
        value = Unsigned(_ber.decode_unsigned(content, GooseDecodeError, f"unsigned of {where}", bits=64))
    elif tag == 0x87:
        if len(content) == 5 and content[0] == 8:
            value = struct.unpack(">f", content[1:])[0]
        elif len(content) == 9 and content[0] == 11:
            value = struct.unpack(">d", content[1:])[0]
        else:
            raise GooseDecodeError(f"floating-point of {where} is neither IEEE single nor double")
    elif tag == 0x89:
        value = content
    elif tag == 0x8A:
        value = _ber.decode_visible(content, GooseDecodeError, f"visible-string of {where}")
    elif tag == 0x91:
        value = UtcTime(*_ber.decode_utc_time(content, GooseDecodeError, f"utc-time of {where}"))
    elif tag in _RAW_TAGS:
        value = RawData(tag, content)
    else:
        raise GooseDecodeError(f"bad tag 0x{tag:02x} in {where}: not an MMS Data type")
    return value, stop


# goosePdu fields by context tag number: name, mandatory.
_PDU_FIELDS = (("gocbRef", True), ("timeAllowedtoLive", True), ("datSet", True), ("goID", False), ("t", True),
               ("stNum", True), ("sqNum", True), ("simulation", True), ("confRev", True), ("ndsCom", True),
               ("numDatSetEntries", True), ("allData", True), ("security", False))
_CONSTRUCTED = 11  # allData


def decode_goose(frame: bytes) -> GooseMessage:
    """Parse one Ethernet frame (as received, without FCS) as IEC 61850-8-1 GOOSE.

    Anything that is not a valid GOOSE frame raises GooseDecodeError with a one-line reason."""
    buf = frame if isinstance(frame, bytes) else bytes(frame)
    link = _frame.parse_link(buf, _frame.ETHERTYPE_GOOSE, "GOOSE", GooseDecodeError)
    start, end = _ber.expect(buf, link.apdu_start, link.apdu_end, 0x61, GooseDecodeError, "goosePdu")
    if end != link.apdu_end:
        raise GooseDecodeError(f"goosePdu ends {link.apdu_end - end} bytes before the end the Length field gives")
    found: list[tuple[int, int] | None] = [None] * len(_PDU_FIELDS)
    last = -1
    pos = start
    while pos < end:
        tag, s, e = _ber.read_tlv(buf, pos, end, GooseDecodeError, "goosePdu")
        number = tag - 0x80 - (0x20 if tag == 0xAB else 0)
        if not 0 <= number < len(_PDU_FIELDS) or (tag >= 0xA0) != (number == _CONSTRUCTED):
            raise GooseDecodeError(f"bad tag 0x{tag:02x} in the goosePdu")
        if number <= last:
            raise GooseDecodeError(f"bad tag 0x{tag:02x} in the goosePdu: {_PDU_FIELDS[number][0]} out of order "
                                   f"or repeated")
        found[number] = (s, e)
        last = number
        pos = e
    for number, (name, mandatory) in enumerate(_PDU_FIELDS):
        if mandatory and found[number] is None:
            raise GooseDecodeError(f"the goosePdu has no {name}")

    def field(number: int) -> bytes:
        span = found[number]
        assert span is not None
        return buf[span[0]:span[1]]

    def unsigned(number: int) -> int:
        return _ber.decode_unsigned(field(number), GooseDecodeError, _PDU_FIELDS[number][0])

    def visible(number: int) -> str:
        return _ber.decode_visible(field(number), GooseDecodeError, _PDU_FIELDS[number][0])

    t_ns, t_quality = _ber.decode_utc_time(field(4), GooseDecodeError, "t")
    values: list[Data] = []
    span = found[_CONSTRUCTED]
    assert span is not None
    pos = span[0]
    while pos < span[1]:
        value, pos = _decode_data(buf, pos, span[1], 0, f"allData entry {len(values)}")
        values.append(value)
    num_entries = unsigned(10)
    if num_entries != len(values):
        raise GooseDecodeError(f"numDatSetEntries is {num_entries}, allData holds {len(values)} entries")
    return GooseMessage(link.dst, link.src, link.vlan, link.app_id, visible(0), unsigned(1), visible(2),
                        None if found[3] is None else visible(3), t_ns, unsigned(5), unsigned(6),
                        _ber.decode_boolean(field(7), GooseDecodeError, "simulation"), unsigned(8),
                        _ber.decode_boolean(field(9), GooseDecodeError, "ndsCom"), num_entries, tuple(values),
                        t_quality, bool(link.reserved1 & _frame.SIMULATE_BIT))


class RetransmitSchedule:
    """When a GOOSE publisher sends, on the caller's clock (integer ns): pure logic, no timer of its own.

    A node calls `on_change(now)` and sends at once (stNum + 1, sqNum 0) with `current_tal_ms`; then,
    whenever `due(now)`, calls `on_repeat(now)` and sends a repeat (sqNum + 1) with `current_tal_ms`.
    Each next message is scheduled from the time this one went out (not from when it was due), so the
    TAL a message announces always covers the wait until the next one."""

    def __init__(self, first_ms: float = 2.0, heartbeat_ms: float = 1000.0, factor: float = 2.0,
                 tal_multiple: float = 2.0) -> None:
        if not (math.isfinite(first_ms) and first_ms > 0):
            raise GooseConfigError(f"first retransmission interval {first_ms} ms is not a positive time")
        if not (math.isfinite(heartbeat_ms) and heartbeat_ms >= first_ms):
            raise GooseConfigError(f"heartbeat {heartbeat_ms} ms is shorter than the first interval {first_ms} ms")
        if not (math.isfinite(factor) and factor > 1.0):
            raise GooseConfigError(f"interval factor {factor} must be greater than 1 (the intervals must grow)")
        if not (math.isfinite(tal_multiple) and tal_multiple >= 1.0):
            raise GooseConfigError(f"TAL multiple {tal_multiple} must be at least 1 (TAL covers the next interval)")
        self.first_ms, self.heartbeat_ms, self.factor, self.tal_multiple = first_ms, heartbeat_ms, factor, tal_multiple
        steps = [first_ms]
        while steps[-1] < heartbeat_ms:
            steps.append(min(steps[-1] * factor, heartbeat_ms))
        self._intervals = tuple(steps)
        self._stage = len(steps) - 1
        self.next_due_ns: int | None = None  # None before the first on_change
        self.current_tal_ms = self.tal_ms(heartbeat_ms)

    def intervals(self) -> tuple[float, ...]:
        """The waits (ms) after a change: first_ms, first_ms x factor, ..., the heartbeat (repeated from then on)."""
        return self._intervals

    def tal_ms(self, interval_ms: float) -> float:
        """timeAllowedToLive of a message followed by the next after interval_ms."""
        return self.tal_multiple * interval_ms

    def on_change(self, now_ns: int) -> None:
        """A new state, sent now: the repeats start again from first_ms."""
        self._stage = 0
        self._schedule(now_ns)

    def due(self, now_ns: int) -> bool:
        return self.next_due_ns is not None and now_ns >= self.next_due_ns

    def on_repeat(self, now_ns: int) -> None:
        """A repeat of the current state, sent now."""
        self._stage = min(self._stage + 1, len(self._intervals) - 1)
        self._schedule(now_ns)

    def _schedule(self, now_ns: int) -> None:
        interval = self._intervals[self._stage]
        self.next_due_ns = now_ns + round(interval * 1e6)
        self.current_tal_ms = self.tal_ms(interval)
