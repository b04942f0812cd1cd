"""The IEC 61850 process-bus codecs (iq_common.iec61850.sv and .goose), no ROS, no network.

Round trips of both SV profiles (VLAN or not, the Simulate bit, every quality bit, smpCnt's wrap), the
counts' scaling and saturation, a foreign merging unit's frame written out here byte by byte from
9-2's tag table (every optional field, long-form lengths), GOOSE with every data type, refusals with
their reasons, and generated damage: random bytes, every truncation, bit flips. A decoder either
returns a frame or raises its codec's LabError, never anything else. tshark's reading of the same
frames is tests/test_iec61850_wire.py.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iq_common.errors import LabError
from iq_common.iec61850 import goose, sv
from iq_common.iec61850.goose import (Array, BitString, GooseConfig, GooseConfigError, GooseDecodeError, GooseEncoder,
                                      RawData, RetransmitSchedule, Structure, Unsigned, UtcTime, decode_goose,
                                      quality_bit_string, quality_from_bit_string)
from iq_common.iec61850.sv import (PROFILES, SvConfig, SvConfigError, SvDecodeError, SvEncodeError, SvEncoder,
                                   decode_sv, from_counts, profile_rate_hz, to_counts)

ROOT = Path(__file__).resolve().parents[1]
SRC_MAC = "02:00:00:00:00:01"
QUALITY_BITS = [sv.VALIDITY_INVALID, sv.VALIDITY_QUESTIONABLE, sv.OVERFLOW, sv.OUT_OF_RANGE, sv.BAD_REFERENCE,
                sv.OSCILLATORY, sv.FAILURE, sv.OLD_DATA, sv.INCONSISTENT, sv.INACCURATE, sv.SOURCE_SUBSTITUTED,
                sv.TEST, sv.OPERATOR_BLOCKED, sv.DERIVED]


def _counts(rng: np.random.Generator, n: int) -> np.ndarray:
    values = rng.integers(sv.INT32_MIN, sv.INT32_MAX, size=(n, 8), endpoint=True, dtype=np.int64).astype(np.int32)
    values[0, :2] = (sv.INT32_MIN, sv.INT32_MAX)
    return values


# Sampled Values

def test_the_quality_constants_are_the_sampled_values_messages_own() -> None:
    # The ROS message states the 7-3 layout once; the wire codec must carry exactly those bits.
    text = (ROOT / "ros_ws/src/iq_msgs/msg/SampledValues.msg").read_text()
    declared = dict(re.findall(r"^uint32 ([A-Z_]+)=(\d+)", text, flags=re.M))
    assert len(declared) == 16
    assert {name: getattr(sv, name) for name in declared} == {name: int(v) for name, v in declared.items()}


def test_profile_rates() -> None:
    assert profile_rate_hz("9-2LE", 50.0) == 4000 and profile_rate_hz("9-2LE", 60.0) == 4800
    assert profile_rate_hz("61869-9", 50.0) == profile_rate_hz("61869-9", 60.0) == 4800
    assert PROFILES["9-2LE"].asdus_per_frame == 1 and PROFILES["61869-9"].asdus_per_frame == 2
    with pytest.raises(SvConfigError, match="neither 50 nor 60"):
        profile_rate_hz("9-2LE", 55.0)
    with pytest.raises(SvConfigError, match="unknown SV profile"):
        profile_rate_hz("9-2XX", 50.0)
    assert SvConfig(sv_id="MU", src_mac=SRC_MAC, f_hz=60.0).smp_rate == 4800


@pytest.mark.parametrize("profile", sorted(PROFILES))
@pytest.mark.parametrize("vlan", [None, (0, 4), (5, 6), (4095, 7)])
@pytest.mark.parametrize("simulation", [False, True])
def test_sv_round_trip(profile: str, vlan: tuple[int, int] | None, simulation: bool) -> None:
    cfg = SvConfig(sv_id="IQLAB_MU0101", src_mac=SRC_MAC, app_id=0x4123, dst_mac="01-0C-CD-04-01-FF",
                   conf_rev=0xFFFFFFFF, smp_synch=sv.SMP_SYNCH_GLOBAL, profile=profile,
                   vlan_id=None if vlan is None else vlan[0], vlan_priority=4 if vlan is None else vlan[1])
    encoder = SvEncoder(cfg)
    n = cfg.asdus_per_frame
    rng = np.random.default_rng(15)
    values = _counts(rng, n)
    quality = rng.integers(0, 1 << 32, size=(n, 8), dtype=np.uint64).astype(np.uint32)
    frame = encoder.encode(1234, values, quality, simulation=simulation)
    assert len(frame) == encoder.frame_length == {1: 124, 2: 221}[n] + (4 if vlan else 0)
    got = decode_sv(frame)
    assert (got.dst, got.src, got.vlan, got.app_id, got.simulation) == ("01:0c:cd:04:01:ff", SRC_MAC, vlan, 0x4123,
                                                                        simulation)
    assert len(got.asdus) == n
    for k, asdu in enumerate(got.asdus):
        assert (asdu.sv_id, asdu.smp_cnt, asdu.conf_rev, asdu.smp_synch) == ("IQLAB_MU0101", 1234 + k, 0xFFFFFFFF, 2)
        assert asdu.values.dtype == np.int32 and asdu.quality.dtype == np.uint32
        np.testing.assert_array_equal(asdu.values, values[k])
        np.testing.assert_array_equal(asdu.quality, quality[k])
        # 9-2LE and the lab's 61869-9 profile carry none of the optional fields
        assert (asdu.dat_set, asdu.refr_tm_ns, asdu.smp_rate, asdu.smp_mod, asdu.gm_identity) == (None,) * 5


@pytest.mark.parametrize("bit", QUALITY_BITS)
def test_every_quality_bit_survives_the_wire(bit: int) -> None:
    encoder = SvEncoder(SvConfig(sv_id="MU", src_mac=SRC_MAC))
    for channel in range(8):
        quality = np.zeros((1, 8), np.uint32)
        quality[0, channel] = bit
        got = decode_sv(encoder.encode(0, np.zeros((1, 8), np.int32), quality)).asdus[0].quality
        assert got.tolist() == quality[0].tolist()
    # the Simulate bit is Reserved1's, apart from the test bit of the quality
    frame = encoder.encode(0, np.zeros((1, 8), np.int32), np.zeros((1, 8), np.uint32), simulation=True)
    assert frame[18:20] == b"\x80\x00" and decode_sv(frame).asdus[0].quality.tolist() == [0] * 8


def test_smp_cnt_wraps_at_the_rate() -> None:
    le = SvEncoder(SvConfig(sv_id="MU", src_mac=SRC_MAC))  # 4000 Hz
    zeros1 = (np.zeros((1, 8), np.int32), np.zeros((1, 8), np.uint32))
    assert [decode_sv(le.encode(k, *zeros1)).asdus[0].smp_cnt for k in (3998, 3999, 4000, 4001, 8000)] == [
        3998, 3999, 0, 1, 0]
    two = SvEncoder(SvConfig(sv_id="MU", src_mac=SRC_MAC, profile="61869-9"))  # 4800 Hz, 2 ASDUs
    zeros2 = (np.zeros((2, 8), np.int32), np.zeros((2, 8), np.uint32))
    assert [a.smp_cnt for a in decode_sv(two.encode(4799, *zeros2)).asdus] == [4799, 0]
    assert [a.smp_cnt for a in decode_sv(two.encode(4798, *zeros2)).asdus] == [4798, 4799]
    # an explicit wrap (smpCnt is INT16U: 65536 at most)
    wide = SvEncoder(SvConfig(sv_id="MU", src_mac=SRC_MAC, smp_rate=65536))
    assert decode_sv(wide.encode(65535, *zeros1)).asdus[0].smp_cnt == 65535
    assert decode_sv(wide.encode(65536, *zeros1)).asdus[0].smp_cnt == 0
    with pytest.raises(SvConfigError, match="smp_rate"):
        SvConfig(sv_id="MU", src_mac=SRC_MAC, smp_rate=65537)


def test_smp_synch_can_change_per_frame() -> None:
    encoder = SvEncoder(SvConfig(sv_id="MU", src_mac=SRC_MAC, profile="61869-9", smp_synch=2))
    zeros = (np.zeros((2, 8), np.int32), np.zeros((2, 8), np.uint32))
    assert [a.smp_synch for a in decode_sv(encoder.encode(0, *zeros)).asdus] == [2, 2]
    assert [a.smp_synch for a in decode_sv(encoder.encode(0, *zeros, smp_synch=0)).asdus] == [0, 0]
    assert [a.smp_synch for a in decode_sv(encoder.encode(0, *zeros)).asdus] == [2, 2]  # the template is untouched


def test_counts_scaling_rounding_and_the_residual_sums() -> None:
    v = np.array([[230_940.0, -115_470.004, 0.004], [1.004, 2.0, -3.0]])
    i = np.array([[1.2344, -0.0004, 2000.0], [0.0014, 0.0026, -1.0]])
    values, overflow = to_counts(v, i)
    assert values.dtype == np.int32 and not overflow.any()
    # mA and 10 mV, to nearest, IN and UN from the unrounded sums
    assert values[0].tolist() == [1234, 0, 2_000_000, 2_001_234, 23_094_000, -11_547_000, 0, 11_547_000]
    assert values[1, :4].tolist() == [1, 3, -1000, -996]
    assert values[1, 4:].tolist() == [100, 200, -300, 0]
    back_v, back_i = from_counts(values)
    np.testing.assert_allclose(back_v, v, atol=0.005 + 1e-9)
    np.testing.assert_allclose(back_i, i, atol=0.0005 + 1e-12)
    one_v, one_i = from_counts(values[0])  # one ASDU's (8,)
    assert one_v.shape == one_i.shape == (1, 3)


def test_counts_saturate_at_the_int32_range_and_say_so() -> None:
    big_a = (sv.INT32_MAX + 1) * sv.CURRENT_A_PER_COUNT  # one count past the top
    i = np.array([[big_a, big_a, 1.0], [np.inf, -np.inf, np.nan], [2_147_483.647, -2_147_483.648, 0.0]])
    v = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [21_474_836.47, 0.0, 0.0]])
    values, overflow = to_counts(v, i)
    assert values[0, :4].tolist() == [sv.INT32_MAX, sv.INT32_MAX, 1000, sv.INT32_MAX]
    assert overflow[0].tolist() == [True, True, False, True, False, False, False, False]  # IN overflows too
    assert values[1, :4].tolist() == [sv.INT32_MAX, sv.INT32_MIN, 0, 0] and overflow[1, :4].all()  # NaN is no count
    assert not overflow[1, 4:].any()
    assert values[2].tolist() == [sv.INT32_MAX, sv.INT32_MIN, 0, -1, sv.INT32_MAX, 0, 0, sv.INT32_MAX]
    assert not overflow[2].any()  # the edges of the range fit
    with pytest.raises(SvEncodeError, match=r"shape \(n, 3\)"):
        to_counts(np.zeros((2, 3)), np.zeros((3, 3)))


@pytest.mark.parametrize("kwargs, reason", [
    ({"sv_id": ""}, "svID"), ({"sv_id": "x" * 130}, "svID"), ({"sv_id": "MU\u00e9"}, "svID"),
    ({"app_id": 0x3FFF}, "APPID"), ({"app_id": 0x8000}, "APPID"), ({"app_id": True}, "APPID"),
    ({"dst_mac": "00:0C:CD:04:00:01"}, "not a multicast"), ({"dst_mac": "01:0C:CD:04:00"}, "MAC"),
    ({"src_mac": "zz:00:00:00:00:01"}, "MAC"), ({"conf_rev": -1}, "confRev"), ({"conf_rev": 1 << 32}, "confRev"),
    ({"smp_synch": 3}, "smpSynch"), ({"vlan_id": 4096}, "VLAN ID"), ({"vlan_priority": 8}, "priority"),
    ({"profile": "9-2"}, "unknown SV profile"), ({"f_hz": 16.7}, "50 nor 60"), ({"smp_rate": 0}, "smp_rate"),
    ({"gm_identity": bytes(8)}, "61869-9 field"), ({"profile": "61869-9", "gm_identity": bytes(7)}, "8 bytes"),
])
def test_a_bad_sv_config_is_refused_in_one_line(kwargs: dict, reason: str) -> None:
    args = {"sv_id": "MU", "src_mac": SRC_MAC, **kwargs}
    with pytest.raises(SvConfigError, match=reason) as info:
        SvConfig(**args)
    assert isinstance(info.value, LabError) and isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


def test_the_encoder_refuses_values_of_the_wrong_shape_or_type() -> None:
    encoder = SvEncoder(SvConfig(sv_id="MU", src_mac=SRC_MAC, profile="61869-9"))
    with pytest.raises(SvEncodeError, match=r"\(2, 8\)"):
        encoder.encode(0, np.zeros((1, 8), np.int32), np.zeros((1, 8), np.uint32))
    with pytest.raises(SvEncodeError, match="int32"):
        encoder.encode(0, np.zeros((2, 8), np.int64), np.zeros((2, 8), np.uint32))


# A foreign merging unit's frame, written out from IEC 61850-9-2's tag table (not with the encoder):
# lengths in the long form where the short would do (BER allows both), every optional field.

def _tlv(tag: int, content: bytes, long_form: bool = True) -> bytes:
    n = len(content)
    if long_form and n < 256:
        length = bytes((0x81, n))
    elif n < 128:
        length = bytes((n,))
    else:
        length = bytes((0x82, n >> 8, n & 0xFF))
    return bytes((tag,)) + length + content


SEQ_DATA = b"".join(struct.pack(">iI", v, q) for v, q in [
    (1500, 0), (-2250, sv.VALIDITY_QUESTIONABLE | sv.INACCURATE), (1, sv.TEST), (-749, 0),
    (100_000, sv.SOURCE_SUBSTITUTED), (-200_000, 0), (314, sv.DERIVED), (-99_686, sv.VALIDITY_INVALID | sv.FAILURE)])


def _foreign_asdu(smp_cnt: int, seq_data: bytes = SEQ_DATA) -> bytes:
    return _tlv(0x30, b"".join([
        _tlv(0x80, b"TESTSET_MU01"),  # svID
        _tlv(0x81, b"TESTSETMU/LLN0$PhsMeas1"),  # datSet
        _tlv(0x82, smp_cnt.to_bytes(2, "big")),  # smpCnt
        _tlv(0x83, (7).to_bytes(4, "big")),  # confRev
        _tlv(0x84, bytes.fromhex("6553f100" "800000" "8a")),  # refrTm: 1700000000.5 s, accuracy 10 bits
        _tlv(0x85, b"\x02"),  # smpSynch: global
        _tlv(0x86, (4000).to_bytes(2, "big")),  # smpRate
        _tlv(0x87, seq_data),  # seqData
        _tlv(0x88, b"\x00\x00"),  # smpMod: samples per nominal period
        _tlv(0x89, bytes.fromhex("0011223344556677")),  # gmIdentity
    ]))


def _sv_frame_of(asdus: list[bytes], vlan: bool = True, security: bool = False) -> bytes:
    pdu = _tlv(0x60, _tlv(0x80, bytes((len(asdus),))) + (_tlv(0x81, b"\x00\x00", long_form=False) if security else b"")
               + _tlv(0xA2, b"".join(asdus), long_form=False))
    tag = bytes.fromhex("8100" "a007") if vlan else b""  # priority 5, VID 7
    head = bytes.fromhex("010ccd040123" "0a0b0c0d0e0f") + tag + bytes.fromhex("88ba" "4001")
    return head + struct.pack(">HHH", 8 + len(pdu), 0x8000, 0) + pdu  # Reserved1: Simulate


def _foreign_frame(n_asdu: int = 2, vlan: bool = True, security: bool = True) -> bytes:
    return _sv_frame_of([_foreign_asdu(3999 + k) for k in range(n_asdu)], vlan, security)


def test_a_foreign_frame_with_every_optional_field_and_long_lengths_decodes() -> None:
    frame = _foreign_frame()
    assert frame[26:28] == b"\x60\x82"  # savPdu's length in 2 octets
    assert frame[30:38] == bytes.fromhex("80810102" "81020000")  # noASDU 2 (long form), security
    got = decode_sv(frame)
    assert (got.dst, got.src, got.vlan, got.app_id, got.simulation) == (
        "01:0c:cd:04:01:23", "0a:0b:0c:0d:0e:0f", (7, 5), 0x4001, True)
    assert [a.smp_cnt for a in got.asdus] == [3999, 4000]
    expected = struct.unpack(">" + "iI" * 8, SEQ_DATA)
    for a in got.asdus:
        assert (a.sv_id, a.dat_set, a.conf_rev, a.smp_synch, a.smp_rate, a.smp_mod) == (
            "TESTSET_MU01", "TESTSETMU/LLN0$PhsMeas1", 7, 2, 4000, 0)
        assert (a.refr_tm_ns, a.refr_tm_quality) == (1_700_000_000_500_000_000, 0x8A)
        assert a.gm_identity == bytes.fromhex("0011223344556677")
        assert a.values.tolist() == list(expected[0::2]) and a.quality.tolist() == list(expected[1::2])
    one = decode_sv(_foreign_frame(n_asdu=1, vlan=False, security=False))
    assert one.vlan is None and len(one.asdus) == 1


def _sv_frame() -> bytes:
    encoder = SvEncoder(SvConfig(sv_id="IQLAB_MU0101", src_mac=SRC_MAC, profile="61869-9", vlan_id=3))
    return encoder.encode(17, _counts(np.random.default_rng(1), 2), np.full((2, 8), sv.TEST, np.uint32))


def _with_length(frame: bytes, delta: int, at: int = 20) -> bytes:
    """The frame with its Length field (at `at`, VLAN-tagged frames) changed by delta."""
    length = struct.unpack_from(">H", frame, at)[0] + delta
    return frame[:at] + struct.pack(">H", length) + frame[at + 2:]


@pytest.mark.parametrize("damage, reason", [
    (lambda f: f[:12] + b"\x08\x00" + f[14:], "wrong EtherType 0x0800"),
    (lambda f: f[:16] + b"\x88\xb8" + f[18:], "wrong EtherType 0x88b8"),
    (lambda f: f[:-1], "truncated"),
    (lambda f: f[:20], "truncated"),
    (lambda f: f + b"\x00", "oversized"),
    (lambda f: f + bytes(1600), "oversized"),
    (lambda f: _with_length(f, 1), "truncated"),
    (lambda f: _with_length(f, -1), "oversized: 1 bytes after the end"),
    (lambda f: f.replace(b"\x80\x0cIQLAB", b"\x80\x7fIQLAB", 1), r"length 127 of ASDU 0 \(tag 0x80\) runs \d+ bytes past the end"),
    (lambda f: _with_length(f, 7 - struct.unpack_from(">H", f, 20)[0]), "less than the 8 bytes"),
    (lambda f: f[:26] + b"\x61" + f[27:], "bad tag 0x61"),
    (lambda f: f.replace(b"\x80\x01\x02", b"\x80\x01\x03", 1), "noASDU is 3"),
    (lambda f: f.replace(b"\x80\x01\x02", b"\x80\x01\x01", 1), "more ASDUs"),
    (lambda f: f.replace(b"\x80\x01\x02", b"\x80\x01\x00", 1), "noASDU is 0"),
    (lambda f: f.replace(b"\x85\x01\x00\x87", b"\x81\x01\x00\x87", 1), "datSet out of order"),
    (lambda f: f.replace(b"\x87\x40", b"\x88\x40", 1), "smpMod of ASDU 0 is 64 octets, not 2"),
    (lambda f: f.replace(b"\x85\x01\x00\x87", b"\x8f\x01\x00\x87", 1), "bad tag 0x8f"),
    (lambda f: f.replace(b"\x80\x0cIQLAB", b"\x80\x0cIQ\x01AB", 1), "VisibleString"),
    (lambda f: f.replace(b"\x80\x0cIQLAB", b"\x80\x80IQLAB", 1), "indefinite length"),
    (lambda f: f.replace(b"\x80\x0cIQLAB", b"\x80\x85IQLAB", 1), "5 octets"),
    (lambda f: f.replace(b"\x82\x02", b"\x82\x01", 1), "smpCnt"),
])
def test_damaged_sv_frames_are_refused_with_the_reason(damage, reason: str) -> None:
    with pytest.raises(SvDecodeError, match=reason) as info:
        decode_sv(damage(_sv_frame()))
    assert "\n" not in str(info.value) and isinstance(info.value, LabError)


def test_a_seq_data_that_is_not_8_by_8_bytes_is_refused() -> None:
    for size in (0, 56, 72, 128):
        asdu = _foreign_asdu(3999, bytes(size))
        with pytest.raises(SvDecodeError, match=f"seqData of ASDU 0 is {size} bytes, not 8 x 8"):
            decode_sv(_sv_frame_of([asdu]))


def test_a_mandatory_field_left_out_is_named() -> None:
    asdu = _tlv(0x30, _tlv(0x80, b"MU") + _tlv(0x82, b"\0\1") + _tlv(0x85, b"\0") + _tlv(0x87, SEQ_DATA))
    with pytest.raises(SvDecodeError, match="ASDU 0 has no confRev"):
        decode_sv(_sv_frame_of([asdu], vlan=False))


# Fuzz: whatever the bytes, a decoder returns or raises its own LabError (any other exception fails here).

def _decodes_or_refuses(decode, error: type[LabError], data: bytes) -> object | None:
    try:
        return decode(data)
    except error as exc:
        assert str(exc) and "\n" not in str(exc)
        return None


def _goose_frame() -> bytes:
    cfg = GooseConfig(gocb_ref="IQRELAY1LD0/LLN0$GO$gcbTrip", dat_set="IQRELAY1LD0/LLN0$dsTrip", go_id="IQRELAY1",
                      src_mac=SRC_MAC, vlan_id=1)
    return GooseEncoder(cfg).encode(5, 2, 1_700_000_000_000_000_000, 4.0, ALL_TYPES, test=True)


ALL_TYPES = (True, False, 0, -1, 127, 128, -129, (1 << 63) - 1, -(1 << 63), Unsigned(0), Unsigned((1 << 64) - 1),
             quality_bit_string(sv.VALIDITY_INVALID | sv.TEST), BitString(0b1011, 4), BitString(0, 0),
             UtcTime(1_700_000_000_250_000_000, 0x0A), 0.5, -1.25, "visible ~ string", b"\x00\xff",
             Structure((True, Unsigned(3), Structure((BitString(1, 2),)))), Array((1, 2, 3)), Array(()),
             RawData(0x8C, bytes.fromhex("000102030405")))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1600))
def test_random_bytes_decode_or_are_refused(data: bytes) -> None:
    _decodes_or_refuses(decode_sv, SvDecodeError, data)
    _decodes_or_refuses(decode_goose, GooseDecodeError, data)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["sv", "goose"]), st.binary(max_size=300))
def test_random_bytes_behind_a_valid_header_decode_or_are_refused(kind: str, tail: bytes) -> None:
    # Past the Ethernet and 9-2/8-1 headers, with a Length that fits, so the BER parsing is what is hit.
    ethertype, decode, error = (b"\x88\xba", decode_sv, SvDecodeError) if kind == "sv" else (
        b"\x88\xb8", decode_goose, GooseDecodeError)
    frame = bytes(6) + bytes(6) + ethertype + struct.pack(">HHHH", 0x4000, 8 + len(tail), 0, 0) + tail
    _decodes_or_refuses(decode, error, frame)
    apdu = (b"\x60" if kind == "sv" else b"\x61") + bytes((0x81, len(tail))) + tail
    frame = bytes(12) + ethertype + struct.pack(">HHHH", 1, 8 + len(apdu), 0, 0) + apdu
    _decodes_or_refuses(decode, error, frame)


def test_every_truncation_of_a_valid_frame_is_refused() -> None:
    for frame, decode, error in ((_sv_frame(), decode_sv, SvDecodeError), (_foreign_frame(), decode_sv, SvDecodeError),
                                 (_goose_frame(), decode_goose, GooseDecodeError)):
        assert _decodes_or_refuses(decode, error, frame) is not None
        for n in range(len(frame)):
            with pytest.raises(error):
                decode(frame[:n])


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(["sv", "foreign", "goose"]),
       st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=6))
def test_bit_flips_of_a_valid_frame_decode_or_are_refused(kind: str, flips: list[tuple[float, int]]) -> None:
    frame = bytearray(_goose_frame() if kind == "goose" else _foreign_frame() if kind == "foreign" else _sv_frame())
    for where, mask in flips:
        frame[int(where * len(frame))] ^= mask
    if kind == "goose":
        _decodes_or_refuses(decode_goose, GooseDecodeError, bytes(frame))
    else:
        got = _decodes_or_refuses(decode_sv, SvDecodeError, bytes(frame))
        assert got is None or all(a.values.shape == a.quality.shape == (8,) for a in got.asdus)


def _same(a: sv.SvFrame, b: sv.SvFrame) -> bool:
    head = (a.dst, a.src, a.vlan, a.app_id, a.simulation, len(a.asdus))
    if head != (b.dst, b.src, b.vlan, b.app_id, b.simulation, len(b.asdus)):
        return False
    fields = ("sv_id", "smp_cnt", "conf_rev", "smp_synch", "dat_set", "refr_tm_ns", "refr_tm_quality", "smp_rate",
              "smp_mod", "gm_identity")
    return all([getattr(x, f) for f in fields] == [getattr(y, f) for f in fields]
               and x.values.dtype == y.values.dtype and x.quality.dtype == y.quality.dtype
               and np.array_equal(x.values, y.values) and np.array_equal(x.quality, y.quality)
               for x, y in zip(a.asdus, b.asdus))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["sv", "sv", "sv", "foreign", "flip", "short"]), st.integers(0, 3999),
                          st.integers(0, 2), st.floats(0.0, 1.0, exclude_max=True), st.integers(1, 255)),
                min_size=1, max_size=12))
def test_the_stream_decoder_gives_what_decode_sv_gives_frame_for_frame(
        frames: list[tuple[str, int, int, float, int]]) -> None:
    """Its fast path (a frame laid out as the last one) must not change a single field or let a bad frame in:
    streams of good frames mixed with foreign ones, bit flips and truncations, each decoded both ways."""
    encoder = SvEncoder(SvConfig(sv_id="IQLAB_MU0101", src_mac=SRC_MAC, profile="61869-9", vlan_id=3))
    rng = np.random.default_rng(len(frames))
    stream = sv.SvStreamDecoder()
    for kind, cnt, synch, where, mask in frames:
        frame = bytearray(encoder.encode(cnt, _counts(rng, 2), rng.integers(0, 2**13, (2, 8)).astype(np.uint32),
                                         simulation=bool(mask & 1), smp_synch=synch))
        if kind == "foreign":
            frame = bytearray(_foreign_frame(n_asdu=1 + mask % 2, vlan=bool(mask & 2), security=bool(mask & 4)))
        elif kind == "flip":
            frame[int(where * len(frame))] ^= mask
        elif kind == "short":
            frame = frame[:int(where * len(frame))]
        try:
            want: sv.SvFrame | None = decode_sv(bytes(frame))
        except SvDecodeError:
            want = None
        try:
            got: sv.SvFrame | None = stream.decode(bytes(frame))
        except SvDecodeError:
            got = None
        assert (want is None) == (got is None)
        assert want is None or got is None or _same(want, got)


def test_the_stream_decoder_takes_a_steady_streams_frames_on_its_fast_path() -> None:
    encoder = SvEncoder(SvConfig(sv_id="IQLAB_MU01", src_mac=SRC_MAC))
    rng = np.random.default_rng(7)
    stream = sv.SvStreamDecoder()
    for k in range(100):
        frame = encoder.encode(k, _counts(rng, 1), np.zeros((1, 8), np.uint32), smp_synch=k % 3)
        assert _same(stream.decode(frame), decode_sv(frame))
    assert stream.fast == 99


# GOOSE

def test_goose_round_trip_with_every_data_type() -> None:
    cfg = GooseConfig(gocb_ref="IQRELAY1LD0/LLN0$GO$gcbTrip", dat_set="IQRELAY1LD0/LLN0$dsTrip", go_id="IQRELAY1_TRIP",
                      app_id=0x3FFF, src_mac=SRC_MAC, conf_rev=(1 << 32) - 1, vlan_id=12, vlan_priority=6,
                      nds_com=True)
    t_ns = 1_700_000_000_123_456_789
    frame = GooseEncoder(cfg).encode((1 << 32) - 1, 0, t_ns, 3.2, ALL_TYPES, test=True)
    got = decode_goose(frame)
    assert (got.dst, got.src, got.vlan, got.app_id) == ("01:0c:cd:01:00:01", SRC_MAC, (12, 6), 0x3FFF)
    assert (got.gocb_ref, got.dat_set, got.go_id) == (cfg.gocb_ref, cfg.dat_set, cfg.go_id)
    assert (got.st_num, got.sq_num, got.tal_ms, got.conf_rev, got.nds_com) == ((1 << 32) - 1, 0, 4, (1 << 32) - 1, True)
    assert got.test and got.simulation_bit and got.t_quality == goose.DEFAULT_TIME_QUALITY
    assert abs(got.t_ns - t_ns) <= 30  # 2^-24 s is 59.6 ns: rounded to nearest, half of it at most
    assert got.num_entries == len(ALL_TYPES)
    assert got.values == ALL_TYPES  # the floats were chosen exact in IEEE single

    plain = GooseConfig(gocb_ref="A/LLN0$GO$g", dat_set="A/LLN0$ds", src_mac=SRC_MAC)
    got = decode_goose(GooseEncoder(plain).encode(1, 1, 0, 2000, [False]))
    assert got.go_id is None and got.vlan is None and not got.test and not got.simulation_bit and got.values == (False,)


@pytest.mark.parametrize("value, encoded", [
    (0, "850100"), (127, "85017f"), (128, "85020080"), (-1, "8501ff"), (-128, "850180"), (-129, "8502ff7f"),
    (1 << 31, "85050080000000"), (Unsigned(255), "860200ff"), (Unsigned(0), "860100"),
    (True, "8301ff"), (False, "830100"), (BitString(0b101, 3), "840205a0"),
    (quality_bit_string(sv.VALIDITY_INVALID), "8403034000"),  # 7-3 "01": bit-string bit 1
    (quality_bit_string(sv.VALIDITY_QUESTIONABLE | sv.TEST), "840303c010"),  # bits 0, 1 and 11
    (UtcTime(1_700_000_000_500_000_000, 0x8A), "91086553f1008000008a"), (1.5, "8705083fc00000"),
    ("ab", "8a026162"), (b"\x01", "890101"), (Structure((True,)), "a2038301ff"), (Array(()), "a100"),
])
def test_data_encodings_follow_ber_and_mms(value, encoded: str) -> None:
    cfg = GooseConfig(gocb_ref="A/LLN0$GO$g", dat_set="A/LLN0$ds", src_mac=SRC_MAC)
    frame = GooseEncoder(cfg).encode(1, 0, 0, 2000, [value])
    assert frame.endswith(bytes.fromhex("ab" + f"{len(encoded) // 2:02x}" + encoded))
    assert decode_goose(frame).values == (value,)


def test_the_quality_bit_string_maps_validity_most_significant_bit_first() -> None:
    for q in [0, *QUALITY_BITS[:-1], 0x1FFF]:
        bits = quality_bit_string(q)
        assert bits.n_bits == 13 and quality_from_bit_string(bits) == q & 0x1FFF
    assert quality_bit_string(sv.VALIDITY_INVALID).value == 0b10  # "01" read from bit 0
    assert quality_bit_string(sv.OVERFLOW).value == sv.OVERFLOW  # the detail bits keep their numbers


def test_utc_time_rounds_to_the_nearest_fraction_and_carries_into_the_second() -> None:
    cfg = GooseConfig(gocb_ref="A/LLN0$GO$g", dat_set="A/LLN0$ds", src_mac=SRC_MAC, time_quality=0)
    for t_ns in (0, 999_999_999, 1_999_999_990, 1_700_000_000_000_000_030):
        got = decode_goose(GooseEncoder(cfg).encode(1, 0, t_ns, 10, [])).t_ns
        assert abs(got - t_ns) <= 30, t_ns
    frame = GooseEncoder(cfg).encode(1, 0, 999_999_999, 10, [])
    assert bytes.fromhex("8408" "00000001" "000000" "00") in frame  # 0.999999999 s is 1 s to 2^-24
    with pytest.raises(goose.GooseEncodeError, match="UtcTime range"):
        GooseEncoder(cfg).encode(1, 0, -1_000_000_000, 10, [])


@pytest.mark.parametrize("kwargs, reason", [
    ({"gocb_ref": ""}, "gocbRef"), ({"dat_set": "d" * 130}, "datSet"), ({"go_id": "\t"}, "goID"),
    ({"app_id": 0x4000}, "APPID"), ({"app_id": -1}, "APPID"), ({"dst_mac": "02:0C:CD:01:00:01"}, "multicast"),
    ({"src_mac": "02:00:00:00:00"}, "MAC"), ({"conf_rev": 1 << 32}, "confRev"), ({"vlan_id": -1}, "VLAN"),
    ({"vlan_priority": -1}, "priority"), ({"nds_com": 1}, "ndsCom"), ({"time_quality": 256}, "time quality"),
])
def test_a_bad_goose_config_is_refused_in_one_line(kwargs: dict, reason: str) -> None:
    args = {"gocb_ref": "A/LLN0$GO$g", "dat_set": "A/LLN0$ds", "src_mac": SRC_MAC, **kwargs}
    with pytest.raises(GooseConfigError, match=reason) as info:
        GooseConfig(**args)
    assert isinstance(info.value, LabError) and "\n" not in str(info.value)


def _nest(value: goose.Data, depth: int) -> goose.Data:
    for _ in range(depth):
        value = Structure((value,))
    return value


@pytest.mark.parametrize("values, reason", [
    ([1 << 63], "INT64"), ([Unsigned(-1)], "unsigned"), ([BitString(8, 3)], "does not fit 3 bits"), (["é"], "Visible"),
    ([None], "not a GOOSE data type"), ([RawData(0x85, b"\x01")], "kept raw"),
    ([_nest(True, 9)], "nested"),
])
def test_the_goose_encoder_refuses_what_goose_cannot_carry(values: list, reason: str) -> None:
    encoder = GooseEncoder(GooseConfig(gocb_ref="A/LLN0$GO$g", dat_set="A/LLN0$ds", src_mac=SRC_MAC))
    with pytest.raises(goose.GooseEncodeError, match=reason):
        encoder.encode(1, 0, 0, 10, values)
    with pytest.raises(goose.GooseEncodeError, match="stNum"):
        encoder.encode(1 << 32, 0, 0, 10, [])
    with pytest.raises(goose.GooseEncodeError, match="timeAllowedToLive"):
        encoder.encode(1, 0, 0, -5, [])


# A foreign publisher's GOOSE, written out from IEC 61850-8-1's tag table (long-form lengths throughout).

HAND_DATA = [_tlv(0x83, b"\xff"), _tlv(0x84, b"\x03\x50\x08"), _tlv(0x85, b"\x00\x00\x00\x05"),  # non-minimal 5
             _tlv(0x86, b"\x00\xff"), _tlv(0x87, b"\x08\xbf\x00\x00\x00"),
             _tlv(0x91, bytes.fromhex("6553f100" "400000" "0a")),
             _tlv(0xA2, _tlv(0x83, b"\x00") + _tlv(0x8A, b"on"))]


def _goose_fields() -> list[tuple[int, bytes]]:
    return [(0x80, b"TESTSETLD0/LLN0$GO$gcb1"), (0x81, (2000).to_bytes(2, "big")), (0x82, b"TESTSETLD0/LLN0$ds1"),
            (0x83, b"TESTSET_GO1"), (0x84, bytes.fromhex("6553f100" "800000" "8a")), (0x85, b"\x05"), (0x86, b"\x02"),
            (0x87, b"\x00"), (0x88, b"\x01"), (0x89, b"\x00"), (0x8A, bytes((len(HAND_DATA),))),
            (0xAB, b"".join(HAND_DATA))]


def _hand_goose(fields: list[tuple[int, bytes]], pdu_tag: int = 0x61) -> bytes:
    pdu = _tlv(pdu_tag, b"".join(_tlv(tag, content) for tag, content in fields))
    head = bytes.fromhex("010ccd010001" "0a0b0c0d0e0f" "8100" "8003" "88b8" "0007")  # priority 4, VID 3
    return head + struct.pack(">HHH", 8 + len(pdu), 0, 0) + pdu


def test_a_foreign_goose_written_by_hand_decodes() -> None:
    got = decode_goose(_hand_goose(_goose_fields()))
    assert (got.vlan, got.app_id, got.gocb_ref, got.tal_ms, got.dat_set, got.go_id) == (
        (3, 4), 7, "TESTSETLD0/LLN0$GO$gcb1", 2000, "TESTSETLD0/LLN0$ds1", "TESTSET_GO1")
    assert (got.t_ns, got.t_quality, got.st_num, got.sq_num, got.test, got.conf_rev, got.nds_com) == (
        1_700_000_000_500_000_000, 0x8A, 5, 2, False, 1, False)
    assert got.values == (True, BitString(0b1_0000_0000_1010, 13), 5, Unsigned(255), -0.5,
                          UtcTime(1_700_000_000_250_000_000, 0x0A), Structure((False, "on")))
    assert quality_from_bit_string(got.values[1]) == sv.VALIDITY_INVALID | sv.OUT_OF_RANGE | sv.OPERATOR_BLOCKED


def _without(fields: list[tuple[int, bytes]], tag: int) -> list[tuple[int, bytes]]:
    return [f for f in fields if f[0] != tag]


def _with(fields: list[tuple[int, bytes]], tag: int, content: bytes) -> list[tuple[int, bytes]]:
    return [(t, content if t == tag else c) for t, c in fields]


def _swapped(fields: list[tuple[int, bytes]], a: int, b: int) -> list[tuple[int, bytes]]:
    out = list(fields)
    i, j = [k for k, (t, _) in enumerate(out) if t in (a, b)]
    out[i], out[j] = out[j], out[i]
    return out


def _all_data(*elements: bytes) -> list[tuple[int, bytes]]:
    return _with(_with(_goose_fields(), 0xAB, b"".join(elements)), 0x8A, bytes((len(elements),)))


def _nested_element(depth: int) -> bytes:
    inner = _tlv(0x83, b"\x00")
    for _ in range(depth):
        inner = _tlv(0xA2, inner)
    return inner


@pytest.mark.parametrize("fields, reason", [
    (_with(_goose_fields(), 0x8A, b"\x05"), "numDatSetEntries is 5, allData holds 7 entries"),
    (_without(_goose_fields(), 0x8A), "has no numDatSetEntries"),
    (_without(_goose_fields(), 0x84), "has no t"),
    (_swapped(_goose_fields(), 0x85, 0x86), "out of order"),
    (_goose_fields() + [(0x80, b"again")], "out of order or repeated"),
    (_with(_goose_fields(), 0x87, b"\xff\xff"), "BOOLEAN of 2 octets"),
    (_with(_goose_fields(), 0x83, b"TESTSET\x7f"), "goID is not a VisibleString"),
    (_with(_goose_fields(), 0x85, b""), "stNum is an INTEGER of 0 octets"),
    (_with(_goose_fields(), 0x86, b"\xfe"), "sqNum = -2 is out of range"),
    (_with(_goose_fields(), 0x81, b"\x01\x00\x00\x00\x00"), "timeAllowedtoLive = 4294967296 is out of range"),
    (_with(_goose_fields(), 0x84, bytes(7)), "t is a UtcTime of 7 octets"),
    (_all_data(_tlv(0x99, b"\x00")), "bad tag 0x99 in allData entry 0"),
    (_all_data(_tlv(0x83, b"\x00"), _tlv(0x84, b"\x08\x50")), "allData entry 1 has a bad unused-bits"),
    (_all_data(_tlv(0x84, b"\x01")), "unused-bits"),
    (_all_data(_tlv(0x87, b"\x0b\xbf\x00\x00\x00")), "neither IEEE single nor double"),
    (_all_data(_tlv(0x85, bytes(9))), "INTEGER of 9 octets"),
    (_all_data(_tlv(0x86, b"\x80")), "unsigned of allData entry 0 = -128"),
    (_all_data(_nested_element(9)), "nested deeper than 8"),
    (_goose_fields() + [(0xAC, b"")], "bad tag 0xac"),
])
def test_damaged_goose_is_refused_with_the_reason(fields: list[tuple[int, bytes]], reason: str) -> None:
    with pytest.raises(GooseDecodeError, match=reason) as info:
        decode_goose(_hand_goose(fields))
    assert "\n" not in str(info.value)


def test_goose_link_layer_refusals() -> None:
    assert decode_goose(_hand_goose(_all_data(_nested_element(8)))).num_entries == 1  # 8 deep is still read
    with pytest.raises(GooseDecodeError, match="bad tag 0x62 where goosePdu"):
        decode_goose(_hand_goose(_goose_fields(), pdu_tag=0x62))
    frame = _goose_frame()
    with pytest.raises(GooseDecodeError, match="wrong EtherType 0x88ba"):
        decode_goose(frame[:16] + b"\x88\xba" + frame[18:])
    with pytest.raises(GooseDecodeError, match="oversized: 4 bytes after"):
        decode_goose(frame + b"\x00\x00\x00\x00")  # an FCS left on is more than the Length field says
    # The smallest GOOSE (one-character names, no goID, no data) is longer than Ethernet's 60-byte minimum, so
    # no valid frame arrives padded: any byte past the Length field is refused.
    tiny = GooseEncoder(GooseConfig(gocb_ref="G", dat_set="D", src_mac=SRC_MAC)).encode(1, 0, 0, 10, [])
    assert len(tiny) == 63 and decode_goose(tiny).gocb_ref == "G"
    with pytest.raises(GooseDecodeError, match="oversized: 1 bytes after"):
        decode_goose(tiny + b"\x00")


# The retransmission schedule

def test_the_retransmission_intervals_double_up_to_the_heartbeat() -> None:
    schedule = RetransmitSchedule()
    assert schedule.intervals() == (2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0, 1000.0)
    assert [schedule.tal_ms(x) for x in schedule.intervals()[:3]] == [4.0, 8.0, 16.0]
    assert RetransmitSchedule(first_ms=1.0, heartbeat_ms=10.0, factor=3.0).intervals() == (1.0, 3.0, 9.0, 10.0)
    assert RetransmitSchedule(first_ms=5.0, heartbeat_ms=5.0).intervals() == (5.0,)


def test_a_node_driven_by_the_schedule_sends_at_those_intervals_with_matching_tal() -> None:
    # A publisher polling every 0.1 ms: a change at 0, another at 1.5 s; the times it sends and the TAL each
    # message announces. Every TAL is 2 x the wait until the next message.
    schedule = RetransmitSchedule()
    assert not schedule.due(0) and schedule.next_due_ns is None
    sent: list[tuple[int, float, str]] = []
    changes = {0, 1_500_000_000}
    for now in range(0, 4_000_000_000, 100_000):
        if now in changes:
            schedule.on_change(now)
            sent.append((now, schedule.current_tal_ms, "change"))
        elif schedule.due(now):
            schedule.on_repeat(now)
            sent.append((now, schedule.current_tal_ms, "repeat"))
    times = [t for t, _, _ in sent]
    gaps_ms = [(b - a) / 1e6 for a, b in zip(times, times[1:])]
    first = [2, 4, 8, 16, 32, 64, 128, 256, 512]  # 1022 ms after the change, then heartbeats
    assert gaps_ms[:9] == first and gaps_ms[9] == 478  # the second change comes 478 ms into the heartbeat wait
    assert gaps_ms[10:19] == first and gaps_ms[19:] == [1000.0] * len(gaps_ms[19:]) and len(gaps_ms[19:]) == 1
    assert [kind for _, _, kind in sent].count("change") == 2
    for (t, tal, _), gap in zip(sent, gaps_ms):
        if gap != 478:
            assert tal == 2 * gap, (t, tal, gap)


def test_a_late_repeat_schedules_the_next_from_when_it_went_out() -> None:
    schedule = RetransmitSchedule()
    schedule.on_change(0)
    assert schedule.next_due_ns == 2_000_000 and schedule.current_tal_ms == 4.0
    schedule.on_repeat(3_000_000)  # 1 ms late
    assert schedule.next_due_ns == 7_000_000 and schedule.current_tal_ms == 8.0


@pytest.mark.parametrize("kwargs, reason", [({"first_ms": 0.0}, "positive"), ({"heartbeat_ms": 1.0}, "shorter"),
                                            ({"factor": 1.0}, "greater than 1"), ({"tal_multiple": 0.5}, "at least 1"),
                                            ({"first_ms": float("nan")}, "positive")])
def test_a_bad_schedule_is_refused(kwargs: dict, reason: str) -> None:
    with pytest.raises(GooseConfigError, match=reason):
        RetransmitSchedule(**kwargs)
