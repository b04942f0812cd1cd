"""Every iq_msgs message round-trips through rclpy's CDR serialization."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from iq_msgs.msg import FaultEvent, RelayState, SampledValues, Trip

floats = st.floats(allow_nan=False, allow_infinity=True, width=64)
u64 = st.integers(min_value=0, max_value=2**64 - 1)
# ROS strings are UTF-8: no NUL (C strings) and no lone surrogates (no UTF-8 form; hypothesis drew one, \ud800).
text = st.text(alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=20)
loops = st.lists(st.sampled_from(["AG", "BG", "CG", "AB", "BC", "CA"]), max_size=6)


def assert_same(a: object, b: object) -> None:
    assert type(a) is type(b)
    for name in a.get_fields_and_field_types():
        x, y = getattr(a, name), getattr(b, name)
        if hasattr(x, "get_fields_and_field_types"):
            assert_same(x, y)
        elif isinstance(x, float):
            assert x == y or (math.isnan(x) and math.isnan(y)), name
        else:
            assert list(x) == list(y) if hasattr(x, "__len__") and not isinstance(x, str) else x == y, name


@given(n=st.integers(0, 50), first=u64, rate=floats, quality=st.integers(0, 2**32 - 1), data=st.data())
def test_sampled_values_round_trip(n: int, first: int, rate: float, quality: int, data: st.DataObject) -> None:
    msg = SampledValues()
    msg.header.frame_id = "bus1"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_765_000_000, 123_456_789
    msg.sv_id, msg.conf_rev, msg.first_sample = "MU01", 7, first
    msg.sample_rate_hz, msg.smp_synch, msg.quality = rate, SampledValues.SMP_SYNCH_GLOBAL, quality
    for name in ("va", "vb", "vc", "ia", "ib", "ic"):
        setattr(msg, name, data.draw(st.lists(floats, min_size=n, max_size=n)))
    assert_same(msg, deserialize_message(serialize_message(msg), SampledValues))


@given(relay=text, element=st.sampled_from(["td21.zone1", "quad.zone1", "quad.zone2"]), loops=loops,
       sample=u64, operate=st.booleans(), test=st.booleans())
def test_trip_round_trip(relay: str, element: str, loops: list[str], sample: int, operate: bool, test: bool) -> None:
    msg = Trip(relay_id=relay, element=element, criterion="time", loops=loops, sample=sample, operate=operate, test=test)
    msg.header.stamp.sec = 42
    assert_same(msg, deserialize_message(serialize_message(msg), Trip))


@given(event=st.integers(0, 5), m_f=floats, r_f=floats, sample=u64, inception=u64, case=text, poles=text)
def test_fault_event_round_trip(event: int, m_f: float, r_f: float, sample: int, inception: int, case: str, poles: str) -> None:
    msg = FaultEvent(event=event, case_id=case, source_kind="GFM2", fault_type="ABCG", m_f=m_f, r_f_ohm=r_f,
                     inception_deg=0.0, inception_sample=inception, sample=sample, poles=poles, relay_id="x")
    msg.inception_stamp.sec, msg.inception_stamp.nanosec = 5, 999_999_999
    assert_same(msg, deserialize_message(serialize_message(msg), FaultEvent))


@given(values=st.lists(floats, min_size=6, max_size=6), blocked=st.booleans(), reason=text)
def test_relay_state_round_trip(values: list[float], blocked: bool, reason: str) -> None:
    msg = RelayState(relay_id="td21", element_kind="td21", sample=10, loops=["AG", "BG", "CG", "AB", "BC", "CA"],
                     psi_op=values, psi_rst=values, running_sum=values, r_ohm=[], x_ohm=[],
                     blocked=blocked, blocked_reason=reason, window_expired=False)
    assert_same(msg, deserialize_message(serialize_message(msg), RelayState))


def test_quality_constants_follow_iec_61850_7_3() -> None:
    # validity is the two lowest bits; "test" is bit 11 in the 9-2LE quality word
    assert SampledValues.VALIDITY_MASK == 0b11
    assert SampledValues.VALIDITY_INVALID == 0b01 and SampledValues.VALIDITY_QUESTIONABLE == 0b11
    assert SampledValues.TEST == 1 << 11


@pytest.mark.parametrize("cls", [SampledValues, Trip, FaultEvent, RelayState])
def test_every_message_has_a_header(cls: type) -> None:
    assert cls.get_fields_and_field_types()["header"] == "std_msgs/Header"
