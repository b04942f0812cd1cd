"""The SampledValues validation helper that every relay node uses."""

from __future__ import annotations

import numpy as np
import pytest

from iq_msgs.msg import SampledValues
from iq_relay.stream import StreamError, batch_from_msg


def make_msg(n: int = 5, first: int = 100) -> SampledValues:
    msg = SampledValues(sv_id="MU01", conf_rev=1, first_sample=first, sample_rate_hz=5000.0)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_765_000_000, 20_000_000
    for k, name in enumerate(("va", "vb", "vc", "ia", "ib", "ic")):
        setattr(msg, name, [float(10 * k + j) for j in range(n)])
    return msg


def test_good_batch_becomes_arrays() -> None:
    batch = batch_from_msg(make_msg())
    assert batch.v.shape == (5, 3) and batch.i.shape == (5, 3)
    np.testing.assert_array_equal(batch.v[:, 1], [10, 11, 12, 13, 14])
    np.testing.assert_array_equal(batch.i[:, 2], [50, 51, 52, 53, 54])
    assert batch.first_sample == 100 and batch.end_sample == 105
    assert batch.stamp_ns == 1_765_000_000_020_000_000


def test_unequal_arrays_are_rejected_with_a_clear_message() -> None:
    msg = make_msg()
    msg.ic = [1.0, 2.0, 3.0, 4.0]
    with pytest.raises(StreamError) as err:
        batch_from_msg(msg)
    text = str(err.value)
    assert "MU01" in text and "first_sample=100" in text
    assert "differ in length" in text and "ic 4" in text and "va 5" in text


def test_empty_batch_is_rejected() -> None:
    with pytest.raises(StreamError, match="no samples"):
        batch_from_msg(make_msg(n=0))


@pytest.mark.parametrize("rate", [0.0, -5000.0, float("nan"), float("inf")])
def test_bad_sample_rate_is_rejected(rate: float) -> None:
    msg = make_msg()
    msg.sample_rate_hz = rate
    with pytest.raises(StreamError, match="sample_rate_hz"):
        batch_from_msg(msg)
