"""IEC 61850-9-2 Sampled Values on the wire: the 9-2LE and IEC 61869-9 profiles, encoder and decoder.

Frame (9-2 5.3.3, 8.5 and Annex A's ASN.1; BER with one-octet context tags):

    Ethernet header, EtherType 0x88BA, APPID, Length, Reserved1 (bit 15: Simulate), Reserved2
    savPdu          0x60  { noASDU 0x80 INTEGER, [security 0x81], seqASDU 0xA2 { ASDU 0x30 ... } }
    ASDU            svID 0x80 VisibleString, [datSet 0x81 VisibleString], smpCnt 0x82 (2 octets),
                    confRev 0x83 (4), [refrTm 0x84 UtcTime (8)], smpSynch 0x85 (1), [smpRate 0x86 (2)],
                    seqData 0x87, [smpMod 0x88 (2)], [gmIdentity 0x89 (8), IEC 61869-9]

The data set is the 9-2LE one (also IEC 61869-9's F4800S2I4U4): IA, IB, IC, IN, UA, UB, UC, UN, each an
INT32 value then its 32-bit quality, big endian: seqData is 8 x 8 = 64 octets. Scaling: 1 mA and 10 mV a
count, primary values.

Profiles. 9-2LE: 80 samples per nominal cycle (4000 Hz at 50 Hz, 4800 Hz at 60 Hz), one ASDU a frame,
the ASDU holding svID, smpCnt, confRev, smpSynch and seqData only (no datSet, refrTm, smpRate).
IEC 61869-9: 4800 Hz at either frequency, two ASDUs a frame; the same mandatory fields and, optionally,
gmIdentity, which is included only when the configuration gives one (`SvConfig.gm_identity`, the PTP
grandmaster's clock identity): the lab's merging unit has no PTP grandmaster, and a gmIdentity it could
not vouch for would tell a subscriber the samples are aligned to a clock they are not. datSet, refrTm,
smpRate and smpMod are left out of both profiles: the subscriber is configured with the data set and
the rate (the profile fixes them), and refrTm would state a refresh time the lab does not measure.

Quality (IEC 61850-7-3, as 9-2LE carries it in the low bits of the 32-bit word and as Wireshark reads
it): bits 1..0 validity, 00 good, 01 invalid, 11 questionable (10 is reserved; some stacks write
invalid as 10, which a subscriber sees here as validity 2, not good); then overflow (2), outOfRange,
badReference, oscillatory, failure, oldData, inconsistent, inaccurate (9), source (10, 1 = substituted),
test (11), operatorBlocked (12), derived (13). The constants are iq_msgs/SampledValues' own.

Own codec, no open61850 or scapy: a merging unit publishing 4000 frames a second from Python has about
250 µs a frame for everything, and a general codec that builds each frame field by field spends most of
that; here a frame is a template computed once from the configuration, and each frame patches smpCnt,
seqData and the Simulate bit in place with struct and numpy: measured (`scripts/bench sv_codec`, one
core of the lab's machine) about 370 k frames/s encoded and 75 k decoded for 9-2LE, 350 k and 45 k for
the two-ASDU 61869-9 frames. An own codec also keeps the product free of extra dependencies. tshark is
the independent decoder of the tests.

The decoder takes any valid 9-2 frame from a foreign merging unit (short and long BER lengths, the
optional fields present or absent, with or without an 802.1Q tag) and refuses anything else with
`SvDecodeError` and a one-line reason: the first line of "bad input gets a clear error".
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from iq_common.errors import LabError
from iq_common.iec61850 import _ber, _frame

__all__ = ["SvConfigError", "SvDecodeError", "SvEncodeError", "SvProfile", "PROFILES", "profile_rate_hz", "SvConfig",
           "SvEncoder", "SvAsdu", "SvFrame", "decode_sv", "SvStreamDecoder", "to_counts", "from_counts", "DATA_SET",
           "N_CHANNELS", "CURRENT_A_PER_COUNT", "VOLTAGE_V_PER_COUNT", "INT32_MIN", "INT32_MAX", "DEFAULT_SV_DST_MAC",
           "SMP_SYNCH_NONE", "SMP_SYNCH_LOCAL", "SMP_SYNCH_GLOBAL",
           "VALIDITY_MASK", "VALIDITY_GOOD", "VALIDITY_INVALID", "VALIDITY_QUESTIONABLE", "OVERFLOW", "OUT_OF_RANGE",
           "BAD_REFERENCE", "OSCILLATORY", "FAILURE", "OLD_DATA", "INCONSISTENT", "INACCURATE",
           "SOURCE_SUBSTITUTED", "TEST", "OPERATOR_BLOCKED", "DERIVED"]


class SvConfigError(LabError, ValueError):
    """A Sampled Values configuration that no frame can carry."""


class SvEncodeError(LabError, ValueError):
    """Values handed to the encoder that do not fit its configuration."""


class SvDecodeError(LabError, ValueError):
    """Bytes that are not a valid IEC 61850-9-2 Sampled Values frame."""


# Quality (IEC 61850-7-3 bit layout as in 9-2LE; equal to iq_msgs/SampledValues' constants).
VALIDITY_MASK = 0b11
VALIDITY_GOOD = 0b00
VALIDITY_INVALID = 0b01
VALIDITY_QUESTIONABLE = 0b11
OVERFLOW = 1 << 2
OUT_OF_RANGE = 1 << 3
BAD_REFERENCE = 1 << 4
OSCILLATORY = 1 << 5
FAILURE = 1 << 6
OLD_DATA = 1 << 7
INCONSISTENT = 1 << 8
INACCURATE = 1 << 9
SOURCE_SUBSTITUTED = 1 << 10
TEST = 1 << 11
OPERATOR_BLOCKED = 1 << 12
DERIVED = 1 << 13

SMP_SYNCH_NONE, SMP_SYNCH_LOCAL, SMP_SYNCH_GLOBAL = 0, 1, 2

DATA_SET = ("IA", "IB", "IC", "IN", "UA", "UB", "UC", "UN")
N_CHANNELS = len(DATA_SET)
CURRENT_A_PER_COUNT = 1e-3  # 9-2LE: 1 mA
VOLTAGE_V_PER_COUNT = 1e-2  # 9-2LE: 10 mV
_COUNTS_PER_A, _COUNTS_PER_V = 1000.0, 100.0
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
DEFAULT_SV_DST_MAC = "01:0C:CD:04:00:01"  # IEC 61850-9-2 multicast range 01-0C-CD-04-00-00 .. 01-0C-CD-04-01-FF
_SEQ_DATA_LENGTH = 8 * N_CHANNELS  # value and quality, 4 octets each, per channel
_MAX_ID = 129  # svID and datSet: VisibleString129 (Ed.2)


@dataclass(frozen=True)
class SvProfile:
    """A publication profile: how many samples a second and how many ASDUs a frame."""

    name: str
    asdus_per_frame: int
    samples_per_cycle: int | None = None  # 9-2LE: the rate follows the nominal frequency
    fixed_rate_hz: int | None = None  # IEC 61869-9: one rate at 50 and at 60 Hz

    def rate_hz(self, f_hz: float) -> int:
        if f_hz not in (50.0, 60.0):
            raise SvConfigError(f"profile {self.name}: nominal frequency {f_hz} Hz is neither 50 nor 60 Hz")
        if self.fixed_rate_hz is not None:
            return self.fixed_rate_hz
        assert self.samples_per_cycle is not None
        return round(self.samples_per_cycle * f_hz)


PROFILES = {"9-2LE": SvProfile("9-2LE", asdus_per_frame=1, samples_per_cycle=80),
            "61869-9": SvProfile("61869-9", asdus_per_frame=2, fixed_rate_hz=4800)}


def _profile(profile: str | SvProfile) -> SvProfile:
    if isinstance(profile, SvProfile):
        return profile
    if profile not in PROFILES:
        raise SvConfigError(f"unknown SV profile {profile!r} (known: {', '.join(PROFILES)})")
    return PROFILES[profile]


def profile_rate_hz(profile: str | SvProfile, f_hz: float) -> int:
    """Samples a second that the profile publishes at nominal frequency f_hz (50 or 60 Hz)."""
    return _profile(profile).rate_hz(f_hz)


def to_counts(v_volts: np.ndarray, i_amps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Primary phase voltages (V) and currents (A), (n, 3) each, as the data set's INT32 counts (n, 8).

    IN = ia + ib + ic and UN = va + vb + vc (residual sums, computed before rounding). Counts are
    rounded to nearest and saturate at the INT32 range; `overflow` (n, 8) marks each saturated count and
    each NaN (sent as 0), which INT32 cannot represent either: the caller sets the quality's OVERFLOW bit
    (and, as IEC 61850-7-3 wants with any detail bit, validity invalid or questionable)."""
    v = np.asarray(v_volts, dtype=np.float64)
    i = np.asarray(i_amps, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or i.shape != v.shape:
        raise SvEncodeError(f"to_counts needs v and i of shape (n, 3) each, got {v.shape} and {i.shape}")
    scaled = np.empty((len(v), N_CHANNELS), dtype=np.float64)
    scaled[:, 0:3] = i
    scaled[:, 4:7] = v
    with np.errstate(invalid="ignore"):  # inf - inf in a residual sum is NaN, flagged below
        scaled[:, 3] = i.sum(axis=1)
        scaled[:, 7] = v.sum(axis=1)
    scaled[:, 0:4] *= _COUNTS_PER_A  # times a whole number, not divided by 1e-3: no extra rounding error
    scaled[:, 4:8] *= _COUNTS_PER_V
    scaled = np.rint(scaled)
    nan = np.isnan(scaled)
    overflow = nan | (scaled > INT32_MAX) | (scaled < INT32_MIN)
    scaled[nan] = 0.0
    return np.clip(scaled, INT32_MIN, INT32_MAX).astype(np.int32), overflow


def from_counts(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The data set's counts ((n, 8) or one ASDU's (8,)) as phase voltages (V) and currents (A), (n, 3)."""
    counts = np.asarray(values).reshape(-1, N_CHANNELS)
    return counts[:, 4:7] * VOLTAGE_V_PER_COUNT, counts[:, 0:3] * CURRENT_A_PER_COUNT


def _check_id(text: object, what: str) -> str:
    if not isinstance(text, str) or not 1 <= len(text) <= _MAX_ID or not _ber.is_visible(text):
        raise SvConfigError(f"{what} {text!r} must be 1 to {_MAX_ID} visible ASCII characters")
    return text


def _check_int(value: object, lo: int, hi: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise SvConfigError(f"{what} {value!r} is not an integer in {lo}..{hi}")
    return int(value)


@dataclass(frozen=True, kw_only=True)
class SvConfig:
    """One SV stream as its merging unit publishes it. Checked when made (SvConfigError, one line)."""

    sv_id: str
    src_mac: str
    app_id: int = 0x4000  # IEC 61850-9-2: 0x4000..0x7FFF
    dst_mac: str = DEFAULT_SV_DST_MAC
    conf_rev: int = 1
    smp_synch: int = SMP_SYNCH_NONE  # 0 none, 1 local clock, 2 global clock
    vlan_id: int | None = None  # None: untagged; 0: priority tag only
    vlan_priority: int = 4  # IEC 61850-9-2 Annex C's default for SV
    profile: str = "9-2LE"
    f_hz: float = 50.0  # nominal frequency, for the 9-2LE rate
    smp_rate: int | None = None  # smpCnt wraps here (the rate in Hz for a 1 s wrap); None: the profile's rate
    gm_identity: bytes | None = None  # IEC 61869-9 only: 8 octets, the PTP grandmaster's clock identity

    def __post_init__(self) -> None:
        _check_id(self.sv_id, "svID")
        _frame.mac_bytes(self.src_mac, "source MAC", SvConfigError)
        if not _frame.mac_bytes(self.dst_mac, "destination MAC", SvConfigError)[0] & 1:
            raise SvConfigError(f"destination MAC {self.dst_mac} is not a multicast address (SV goes to a group, "
                                f"01-0C-CD-04-xx-xx)")
        _check_int(self.app_id, 0x4000, 0x7FFF, "SV APPID")
        _check_int(self.conf_rev, 0, (1 << 32) - 1, "confRev")
        _check_int(self.smp_synch, 0, 2, "smpSynch (0 none, 1 local, 2 global)")
        if self.vlan_id is not None:
            _check_int(self.vlan_id, 0, 4095, "VLAN ID")
        _check_int(self.vlan_priority, 0, 7, "VLAN priority")
        profile = _profile(self.profile)
        rate = profile.rate_hz(self.f_hz)
        if self.smp_rate is None:
            object.__setattr__(self, "smp_rate", rate)
        _check_int(self.smp_rate, 1, 1 << 16, "smp_rate (the smpCnt wrap, INT16U counts 0..65535)")
        if self.gm_identity is not None:
            if profile.name != "61869-9":
                raise SvConfigError(f"gmIdentity is an IEC 61869-9 field; profile {profile.name} has none")
            if not isinstance(self.gm_identity, bytes) or len(self.gm_identity) != 8:
                raise SvConfigError(f"gmIdentity {self.gm_identity!r} must be 8 bytes (a PTP clock identity)")

    @property
    def asdus_per_frame(self) -> int:
        return _profile(self.profile).asdus_per_frame

    @property
    def rate_hz(self) -> int:
        """Samples a second of the profile at f_hz."""
        return profile_rate_hz(self.profile, self.f_hz)


class SvEncoder:
    """Frames of one stream: a template made once, patched per frame (smpCnt, smpSynch, seqData, Simulate)."""

    def __init__(self, cfg: SvConfig) -> None:
        self.cfg = cfg
        n = cfg.asdus_per_frame
        assert cfg.smp_rate is not None
        self._rate = cfg.smp_rate
        # One ASDU's content; the offsets below are of values within it.
        fields = [(0x80, cfg.sv_id.encode("ascii")), (0x82, b"\0\0"), (0x83, cfg.conf_rev.to_bytes(4, "big")),
                  (0x85, bytes((cfg.smp_synch,))), (0x87, bytes(_SEQ_DATA_LENGTH))]
        if cfg.gm_identity is not None:
            fields.append((0x89, cfg.gm_identity))
        parts = [_ber.tlv(tag, value) for tag, value in fields]
        # Where each field's value starts within the ASDU's content (after its tag and length octets).
        at = [sum(len(p) for p in parts[:k]) + len(parts[k]) - len(fields[k][1]) for k in range(len(parts))]
        content = b"".join(parts)
        asdu = _ber.tlv(0x30, content)
        asdu_head = len(asdu) - len(content)
        seq_asdu = _ber.tlv(0xA2, asdu * n)
        no_asdu = _ber.tlv(0x80, _ber.encode_unsigned(n))
        pdu_content = no_asdu + seq_asdu
        pdu = _ber.tlv(0x60, pdu_content)
        link = _frame.header(_frame.mac_bytes(cfg.dst_mac, "", SvConfigError),
                             _frame.mac_bytes(cfg.src_mac, "", SvConfigError), cfg.vlan_id, cfg.vlan_priority,
                             _frame.ETHERTYPE_SV, cfg.app_id, len(pdu))
        self._template = link + pdu
        self._reserved1 = len(link) - 4
        first_asdu = len(link) + (len(pdu) - len(pdu_content)) + len(no_asdu) + (len(seq_asdu) - n * len(asdu))
        starts = [first_asdu + k * len(asdu) + asdu_head for k in range(n)]
        self._smp_cnt_at = [s + at[1] for s in starts]
        self._smp_synch_at = [s + at[3] for s in starts]
        self._seq_data_at = [s + at[4] for s in starts]
        self._n = n
        self._seq = np.zeros((n, N_CHANNELS, 2), dtype=">i4")  # value, quality: seqData's layout
        self._cnt = struct.Struct(">H")

    @property
    def frame_length(self) -> int:
        return len(self._template)

    def encode(self, smp_cnt_first: int, values: np.ndarray, quality: np.ndarray, simulation: bool = False,
               smp_synch: int | None = None) -> bytes:
        """One frame of the profile's ASDUs: values (n_asdu, 8) int32 counts, quality (n_asdu, 8) uint32.

        ASDU k carries smpCnt (smp_cnt_first + k) mod smp_rate. `simulation` sets Reserved1's Simulate
        bit (Ed.2); smp_synch, if given, overrides the configured smpSynch in this frame (a merging unit
        that loses or regains its clock)."""
        n = self._n
        if values.shape != (n, N_CHANNELS) or quality.shape != (n, N_CHANNELS):
            raise SvEncodeError(f"values and quality must be ({n}, {N_CHANNELS}) for profile {self.cfg.profile}, "
                                f"got {values.shape} and {quality.shape}")
        if values.dtype != np.int32 or quality.dtype not in (np.uint32, np.int32):
            raise SvEncodeError(f"values must be int32 counts and quality uint32, got {values.dtype} and "
                                f"{quality.dtype}")
        buf = bytearray(self._template)
        if simulation:
            buf[self._reserved1] = 0x80
        seq = self._seq
        seq[:, :, 0] = values
        seq[:, :, 1] = quality.view(np.int32)
        raw = seq.tobytes()
        for k in range(n):
            self._cnt.pack_into(buf, self._smp_cnt_at[k], (smp_cnt_first + k) % self._rate)
            at = self._seq_data_at[k]
            buf[at:at + _SEQ_DATA_LENGTH] = raw[k * _SEQ_DATA_LENGTH:(k + 1) * _SEQ_DATA_LENGTH]
            if smp_synch is not None:
                buf[self._smp_synch_at[k]] = smp_synch
        return bytes(buf)


@dataclass(frozen=True, eq=False)
class SvAsdu:
    """One ASDU as received; the optional fields are None where the frame leaves them out."""

    sv_id: str
    smp_cnt: int
    conf_rev: int
    smp_synch: int
    values: np.ndarray  # int32 (8,): IA IB IC IN UA UB UC UN counts
    quality: np.ndarray  # uint32 (8,)
    dat_set: str | None = None
    refr_tm_ns: int | None = None
    refr_tm_quality: int | None = None  # the UtcTime's time-quality octet
    smp_rate: int | None = None
    smp_mod: int | None = None  # 0 samples per nominal period, 1 per second, 2 seconds per sample
    gm_identity: bytes | None = None


@dataclass(frozen=True, eq=False)
class SvFrame:
    """One SV frame as received."""

    dst: str  # lower-case, colon-separated
    src: str
    vlan: tuple[int, int] | None  # (VID, priority), None when untagged
    app_id: int
    simulation: bool  # Reserved1 bit 15
    asdus: list[SvAsdu]


# ASDU fields by context tag number: name, fixed content length (None: a VisibleString), mandatory.
_ASDU_FIELDS = (("svID", None, True), ("datSet", None, False), ("smpCnt", 2, True), ("confRev", 4, True),
                ("refrTm", 8, False), ("smpSynch", 1, True), ("smpRate", 2, False),
                ("seqData", _SEQ_DATA_LENGTH, True), ("smpMod", 2, False), ("gmIdentity", 8, False))
_SEQ_DATA = struct.Struct(">" + "iI" * N_CHANNELS)


def _asdu(buf: bytes, pos: int, end: int, k: int) -> tuple[SvAsdu, list[tuple[int, int] | None]]:
    where = f"ASDU {k}"
    found: list[tuple[int, int] | None] = [None] * len(_ASDU_FIELDS)
    last = -1
    while pos < end:
        tag, start, stop = _ber.read_tlv(buf, pos, end, SvDecodeError, where)
        number = tag - 0x80
        if not 0 <= number < len(_ASDU_FIELDS):
            raise SvDecodeError(f"bad tag 0x{tag:02x} in {where} (its fields are 0x80..0x89)")
        if number <= last:
            raise SvDecodeError(f"bad tag 0x{tag:02x} in {where}: {_ASDU_FIELDS[number][0]} out of order or repeated")
        name, size, _ = _ASDU_FIELDS[number]
        if size is not None and stop - start != size:
            if name == "seqData":
                raise SvDecodeError(f"seqData of {where} is {stop - start} bytes, not {N_CHANNELS} x 8 "
                                    f"(IA..UN, INT32 value and quality each)")
            raise SvDecodeError(f"{name} of {where} is {stop - start} octets, not {size}")
        found[number] = (start, stop)
        last = number
        pos = stop
    for number, (name, _, mandatory) in enumerate(_ASDU_FIELDS):
        if mandatory and found[number] is None:
            raise SvDecodeError(f"{where} has no {name}")

    def field(number: int) -> bytes:
        span = found[number]
        assert span is not None
        return buf[span[0]:span[1]]

    def optional_int(number: int) -> int | None:
        return None if found[number] is None else int.from_bytes(field(number), "big")

    sv_id = _ber.decode_visible(field(0), SvDecodeError, f"svID of {where}")
    dat_set = None if found[1] is None else _ber.decode_visible(field(1), SvDecodeError, f"datSet of {where}")
    refr = None if found[4] is None else _ber.decode_utc_time(field(4), SvDecodeError, f"refrTm of {where}")
    seq = _SEQ_DATA.unpack_from(field(7))
    return SvAsdu(sv_id, int.from_bytes(field(2), "big"), int.from_bytes(field(3), "big"), field(5)[0],
                  np.array(seq[0::2], dtype=np.int32), np.array(seq[1::2], dtype=np.uint32), dat_set,
                  None if refr is None else refr[0], None if refr is None else refr[1], optional_int(6),
                  optional_int(8), None if found[9] is None else field(9)), found


def decode_sv(frame: bytes) -> SvFrame:
    """Parse one Ethernet frame (as received, without FCS) as IEC 61850-9-2 Sampled Values.

    Anything that is not a valid SV frame raises SvDecodeError with a one-line reason."""
    return _decode(frame if isinstance(frame, bytes) else bytes(frame))[0]


def _decode(buf: bytes) -> tuple[SvFrame, list[list[tuple[int, int] | None]]]:
    """decode_sv, and where each ASDU's fields lie in the frame (their contents' spans, None if absent)."""
    link = _frame.parse_link(buf, _frame.ETHERTYPE_SV, "Sampled Values", SvDecodeError)
    start, end = _ber.expect(buf, link.apdu_start, link.apdu_end, 0x60, SvDecodeError, "savPdu")
    if end != link.apdu_end:
        raise SvDecodeError(f"savPdu ends {link.apdu_end - end} bytes before the end the Length field gives")
    n_start, n_stop = _ber.expect(buf, start, end, 0x80, SvDecodeError, "noASDU")
    n_asdu = _ber.decode_unsigned(buf[n_start:n_stop], SvDecodeError, "noASDU", bits=16)
    if n_asdu == 0:
        raise SvDecodeError("noASDU is 0")
    tag, s_start, s_stop = _ber.read_tlv(buf, n_stop, end, SvDecodeError, "seqASDU")
    if tag == 0x81:  # security (reserved for future definition): skipped
        tag, s_start, s_stop = _ber.read_tlv(buf, s_stop, end, SvDecodeError, "seqASDU")
    if tag != 0xA2:
        raise SvDecodeError(f"bad tag 0x{tag:02x} where seqASDU (0xa2) belongs")
    if s_stop != end:
        raise SvDecodeError(f"{end - s_stop} bytes after seqASDU in the savPdu")
    asdus: list[SvAsdu] = []
    spans: list[list[tuple[int, int] | None]] = []
    pos = s_start
    while pos < s_stop:
        if len(asdus) == n_asdu:
            raise SvDecodeError(f"more ASDUs than noASDU = {n_asdu}")
        a_start, a_stop = _ber.expect(buf, pos, s_stop, 0x30, SvDecodeError, f"ASDU {len(asdus)}")
        asdu, found = _asdu(buf, a_start, a_stop, len(asdus))
        asdus.append(asdu)
        spans.append(found)
        pos = a_stop
    if len(asdus) != n_asdu:
        raise SvDecodeError(f"noASDU is {n_asdu}, the frame holds {len(asdus)} ASDUs")
    simulation = bool(link.reserved1 & _frame.SIMULATE_BIT)
    return SvFrame(link.dst, link.src, link.vlan, link.app_id, simulation, asdus), spans


_SMP_CNT, _REFR_TM, _SMP_SYNCH, _SEQ = 2, 4, 5, 7  # the ASDU fields a stream's frames differ in
_SEQ_DTYPE = np.dtype([("v", ">i4"), ("q", ">u4")])


@dataclass(frozen=True, eq=False)
class _Layout:
    """A decoded frame with the spans of what changes from frame to frame (smpCnt, refrTm, smpSynch, seqData)
    cut out: any frame of this size that has the same bytes everywhere else has the same structure, tags and
    lengths, and the same values of every other field."""

    size: int
    static: tuple[tuple[int, int, bytes], ...]  # (start, stop, bytes) of each stretch outside those spans
    frame: SvFrame
    spans: tuple[tuple[tuple[int, int], tuple[int, int] | None, tuple[int, int], tuple[int, int]], ...]

    @classmethod
    def of(cls, buf: bytes, frame: SvFrame, spans: list[list[tuple[int, int] | None]]) -> _Layout:
        per_asdu = []
        cuts: list[tuple[int, int]] = []
        for found in spans:
            cnt, refr, synch, seq = found[_SMP_CNT], found[_REFR_TM], found[_SMP_SYNCH], found[_SEQ]
            assert cnt is not None and synch is not None and seq is not None  # mandatory, checked by _asdu
            per_asdu.append((cnt, refr, synch, seq))
            cuts += [c for c in (cnt, refr, synch, seq) if c is not None]
        static, pos = [], 0
        for start, stop in sorted(cuts):
            if start > pos:
                static.append((pos, start, buf[pos:start]))
            pos = stop
        if pos < len(buf):
            static.append((pos, len(buf), buf[pos:]))
        return cls(len(buf), tuple(static), frame, tuple(per_asdu))

    def matches(self, buf: bytes) -> bool:
        return len(buf) == self.size and all(buf[a:b] == part for a, b, part in self.static)

    def decode(self, buf: bytes) -> SvFrame:
        asdus = []
        for a, (cnt, refr, synch, seq) in zip(self.frame.asdus, self.spans):
            pairs = np.frombuffer(buf, dtype=_SEQ_DTYPE, count=N_CHANNELS, offset=seq[0])
            t_ns, t_q = (None, None) if refr is None else _ber.decode_utc_time(
                buf[refr[0]:refr[1]], SvDecodeError, "refrTm")
            asdus.append(SvAsdu(a.sv_id, int.from_bytes(buf[cnt[0]:cnt[1]], "big"), a.conf_rev, buf[synch[0]],
                                pairs["v"].astype(np.int32), pairs["q"].astype(np.uint32), a.dat_set, t_ns, t_q,
                                a.smp_rate, a.smp_mod, a.gm_identity))
        f = self.frame
        return SvFrame(f.dst, f.src, f.vlan, f.app_id, f.simulation, asdus)


class SvStreamDecoder:
    """decode_sv for the frames of one stream: the same result, frame for frame, and about 2.5 times faster
    (measured here: 12 µs against 30 µs a 9-2LE frame) on a frame laid out as the last one decoded in full
    (same size, same bytes outside smpCnt, refrTm, smpSynch and seqData), which is every frame of a steady
    stream. Any other frame is decoded in full (and refused as decode_sv refuses it); a valid one becomes the
    layout the next frames are compared with."""

    def __init__(self) -> None:
        self._layout: _Layout | None = None
        self.fast = 0  # frames taken by the layout

    def decode(self, frame: bytes) -> SvFrame:
        buf = frame if isinstance(frame, bytes) else bytes(frame)
        layout = self._layout
        if layout is not None and layout.matches(buf):
            self.fast += 1
            return layout.decode(buf)
        decoded, spans = _decode(buf)
        self._layout = _Layout.of(buf, decoded, spans)
        return decoded
