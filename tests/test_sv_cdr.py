"""grid_sim.sv_cdr reads and writes SampledValues exactly as rclpy does, and refuses what is not one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from grid_sim import sv_cdr
from iq_msgs.msg import SampledValues

text = st.text(alphabet=st.characters(blacklist_characters="\x00"), max_size=12)
u32 = st.integers(0, 2**32 - 1)
doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)


def message(stamp: tuple[int, int], frame_id: str, sv_id: str, conf_rev: int, first: int, rate: float,
            synch: int, quality: int, columns: list[list[float]]) -> SampledValues:
    msg = SampledValues(sv_id=sv_id, conf_rev=conf_rev, first_sample=first, sample_rate_hz=rate, smp_synch=synch,
                        quality=quality)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame_id
    msg.va, msg.vb, msg.vc, msg.ia, msg.ib, msg.ic = columns
    return msg


fields = dict(stamp=st.tuples(st.integers(-2**31, 2**31 - 1), u32), frame_id=text, sv_id=text, conf_rev=u32,
              first=st.integers(0, 2**64 - 1), rate=doubles, synch=st.integers(0, 255), quality=u32)


@given(n=st.integers(0, 30), data=st.data(), **fields)
def test_decode_reads_what_rclpy_writes(n: int, data: st.DataObject, **f) -> None:
    columns = [data.draw(st.lists(doubles, min_size=n, max_size=n)) for _ in range(6)]
    msg = message(columns=columns, **f)
    frame = sv_cdr.decode(bytes(serialize_message(msg)))
    assert (frame.stamp_sec, frame.stamp_nanosec) == f["stamp"]
    assert (frame.frame_id, frame.sv_id, frame.conf_rev, frame.first_sample) == (f["frame_id"], f["sv_id"],
                                                                                  f["conf_rev"], f["first"])
    assert np.array_equal(frame.sample_rate_hz, f["rate"], equal_nan=True)
    assert (frame.smp_synch, frame.quality, frame.lengths) == (f["synch"], f["quality"], (n,) * 6)
    assert frame.samples.shape == (n, 6) and frame.samples.flags.c_contiguous
    assert np.array_equal(frame.samples, np.array(columns).T.reshape(n, 6), equal_nan=True)


@given(lengths=st.lists(st.integers(0, 6), min_size=6, max_size=6), sv_id=text)
def test_unequal_lengths_are_reported_not_joined(lengths: list[int], sv_id: str) -> None:
    columns = [[float(k)] * n for k, n in enumerate(lengths)]
    frame = sv_cdr.decode(bytes(serialize_message(message((1, 2), "bus1", sv_id, 1, 0, 5e3, 0, 0, columns))))
    assert frame.lengths == tuple(lengths)
    if len(set(lengths)) == 1:
        assert np.array_equal(frame.samples, np.array(columns).T.reshape(lengths[0], 6))
    else:
        assert frame.samples.shape == (0, 6)


@given(n=st.integers(0, 30), data=st.data(), **fields)
def test_encode_writes_what_rclpy_reads(n: int, data: st.DataObject, **f) -> None:
    arrays = np.array(data.draw(st.lists(doubles, min_size=6 * n, max_size=6 * n))).reshape(n, 6)
    raw = sv_cdr.encode(stamp_sec=f["stamp"][0], stamp_nanosec=f["stamp"][1], frame_id=f["frame_id"],
                        sv_id=f["sv_id"], conf_rev=f["conf_rev"], first_sample=f["first"], sample_rate_hz=f["rate"],
                        smp_synch=f["synch"], quality=f["quality"], v=arrays[:, :3], i=arrays[:, 3:])
    expected = message(columns=[arrays[:, k].tolist() for k in range(6)], **f)
    got = deserialize_message(raw, SampledValues)
    for name in ("sv_id", "conf_rev", "first_sample", "smp_synch", "quality"):
        assert getattr(got, name) == getattr(expected, name), name
    assert got.header == expected.header
    assert np.array_equal(got.sample_rate_hz, f["rate"], equal_nan=True)
    for k, name in enumerate(sv_cdr.PHASES):
        assert np.array_equal(np.asarray(getattr(got, name)), arrays[:, k], equal_nan=True), name
    if n:  # rclpy's own buffer is longer than what it writes when the sequences are empty
        assert len(raw) == len(serialize_message(expected))
    assert sv_cdr.decode(raw).lengths == (n,) * 6


def test_every_truncation_is_refused_with_a_reason() -> None:
    raw = bytes(serialize_message(message((1, 2), "bus1", "MU01", 1, 10, 5e3, 2, 0, [[1.0, 2.0]] * 6)))
    for cut in range(len(raw)):  # a double ends this message: every shorter prefix is damaged
        with pytest.raises(sv_cdr.CdrError):
            sv_cdr.decode(raw[:cut])
    assert sv_cdr.decode(raw).lengths == (2,) * 6


@given(st.binary(max_size=300))
def test_arbitrary_bytes_parse_or_raise_cdr_error(raw: bytes) -> None:
    try:
        frame = sv_cdr.decode(b"\x00\x01\x00\x00" + raw)
    except sv_cdr.CdrError:
        return
    assert frame.samples.shape[1] == 6


def test_big_endian_is_refused() -> None:
    raw = bytearray(serialize_message(message((1, 2), "", "", 1, 0, 5e3, 0, 0, [[1.0]] * 6)))
    raw[1] = 0
    with pytest.raises(sv_cdr.CdrError, match="little-endian"):
        sv_cdr.decode(bytes(raw))
