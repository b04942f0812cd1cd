"""RelayChannel (guard + element, what a relay node runs) fed fuzzed real streams."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grid_sim.emt import Scenario, simulate
from iq_relay.channel import RelayChannel
from iq_relay.guard import QUALITY_INVALID, QUALITY_QUESTIONABLE, QUALITY_TEST
from iq_relay.stream import SampleBatch, StreamError

N = 5
FS = 5000.0


@lru_cache(maxsize=None)
def stream(fault: str) -> tuple[np.ndarray, np.ndarray]:
    rec = simulate(Scenario(source="SG", fault_type=fault, m_f=0.5, r_f_ohm=0.0, duration_s=0.8))
    return rec.v, rec.i


def batches(v: np.ndarray, i: np.ndarray, quality: int = 0) -> list[SampleBatch]:
    return [SampleBatch("MU01", 1, k, FS, k * 200_000, quality, v[k:k + N], i[k:k + N]) for k in range(0, len(v), N)]


def with_(b: SampleBatch, **kw: object) -> SampleBatch:
    fields = dict(sv_id=b.sv_id, conf_rev=b.conf_rev, first_sample=b.first_sample, sample_rate_hz=b.sample_rate_hz,
                  stamp_ns=b.stamp_ns, quality=b.quality, v=b.v, i=b.i)
    fields.update(kw)
    return SampleBatch(**fields)  # type: ignore[arg-type]


DEFECTS = ("gap", "repeat", "reorder", "nan", "inf", "invalid_zeros", "questionable_spike", "rate", "conf_rev",
           "unreadable", "test_flag")


def damage(good: list[SampleBatch], plan: list[tuple[str, int]]) -> list[SampleBatch | str]:
    """Apply defects at batch positions; a str stands for a message that cannot be read at all."""
    out: list[SampleBatch | str] = list(good)
    for defect, pos in sorted(plan, key=lambda p: -p[1]):
        pos = min(pos, len(out) - 3)
        b = out[pos]
        if isinstance(b, str):
            continue
        if defect == "gap":
            del out[pos:pos + 7]
        elif defect == "repeat":
            out.insert(pos + 1, b)
        elif defect == "reorder" and not isinstance(out[pos + 1], str):
            out[pos], out[pos + 1] = out[pos + 1], out[pos]
        elif defect in ("nan", "inf"):
            v = b.v.copy()
            v[1, 2] = np.nan if defect == "nan" else np.inf
            out[pos] = with_(b, v=v)
        elif defect == "invalid_zeros":  # a collapsed voltage, flagged invalid: looks like a close-in fault
            out[pos] = with_(b, v=np.zeros_like(b.v), i=np.zeros_like(b.i), quality=QUALITY_INVALID)
        elif defect == "questionable_spike":
            out[pos] = with_(b, i=b.i * 20.0, quality=QUALITY_QUESTIONABLE)
        elif defect == "rate":
            out[pos] = with_(b, sample_rate_hz=4000.0)
        elif defect == "conf_rev":
            out[pos] = with_(b, conf_rev=2)
        elif defect == "unreadable":
            out[pos] = "arrays differ in length"
        elif defect == "test_flag":
            out[pos] = with_(b, quality=QUALITY_TEST)
    return out


def run(kind: str, items: list[SampleBatch | str]) -> list:
    channel = RelayChannel(kind, {}, fs_hz=FS)
    decisions = []
    for item in items:
        if isinstance(item, str):
            channel.reject(item)
            continue
        decisions += channel.feed(item).decisions
    return decisions


plans = st.lists(st.tuples(st.sampled_from(DEFECTS), st.integers(60, 150)), min_size=1, max_size=6)


@settings(max_examples=25, deadline=None)
@given(plan=plans)
def test_a_healthy_stream_with_any_defects_never_trips(plan: list[tuple[str, int]]) -> None:
    items = damage(batches(*stream("none")), plan)
    assert run("td21", items) == []
    assert run("quad", items) == []


def test_without_the_guard_the_same_defects_would_look_like_faults() -> None:
    """The fuzz above is not vacuous: collapsed-voltage samples fed as good data make the TD21 trip
    (the quadrilateral sees no current there and stays out, which is right for it)."""
    good = batches(*stream("none"))
    zeros = [with_(b, v=np.zeros_like(b.v), i=np.zeros_like(b.i)) for b in good[100:140]]
    as_data = good[:100] + zeros + good[140:]
    assert run("td21", as_data) != []


def test_decisions_on_test_flagged_data_are_marked_test() -> None:
    v, i = stream("ABCG")
    items = batches(v, i, quality=QUALITY_TEST)
    for kind in ("td21", "quad"):
        decisions = run(kind, items)
        assert decisions and all(d.test for d in decisions)
        live = run(kind, batches(v, i))
        assert [(d.sample, d.event.loops) for d in decisions] == [(d.sample, d.event.loops) for d in live]


@pytest.mark.parametrize("size", [1, 7, 100])
def test_the_channel_decides_the_same_whatever_the_batch_size(size: int) -> None:
    v, i = stream("ABCG")
    ref = [(d.sample, d.event.element, d.event.loops, d.event.operate) for d in run("td21", batches(v, i))]
    other = [SampleBatch("MU01", 1, k, FS, k * 200_000, 0, v[k:k + size], i[k:k + size]) for k in range(0, len(v), size)]
    got = [(d.sample, d.event.element, d.event.loops, d.event.operate) for d in run("td21", other)]
    assert got == ref and ref


def test_an_unusable_sampling_rate_blocks_with_the_reason() -> None:
    v, i = stream("ABCG")
    channel = RelayChannel("td21", {}, fs_hz=FS)
    out = channel.feed(SampleBatch("MU01", 1, 0, 4321.0, 0, 0, v[:5], i[:5]))
    assert out.guard.blocked and "4321" in out.guard.reason and not out.decisions


def test_a_message_with_unequal_arrays_is_refused_before_the_channel() -> None:
    from iq_msgs.msg import SampledValues
    from iq_relay.stream import batch_from_msg

    msg = SampledValues(sv_id="MU01", first_sample=0, sample_rate_hz=FS, va=[1.0] * 5, vb=[1.0] * 5, vc=[1.0] * 4,
                        ia=[0.0] * 5, ib=[0.0] * 5, ic=[0.0] * 5)
    with pytest.raises(StreamError, match="differ in length"):
        batch_from_msg(msg)


@pytest.mark.parametrize("kind", ["td21", "quad"])
@pytest.mark.parametrize("break_", ["gap", "unreadable"])
def test_a_restart_releases_the_trips_standing_so_the_next_trip_is_a_new_one(kind: str, break_: str) -> None:
    """A fault, its trip, then the stream breaks while the trip stands: the restart publishes its reset at the
    break (the element asserts nothing any more), and the same fault played again trips again as an operate
    after a reset, not as a repeat of a trip that never dropped."""
    good = batches(*stream("ABCG"))
    fault_from = int(0.2 * FS) // N
    shot = good[:fault_from + 60]  # the pre-fault, then 60 ms of the fault: tripped by then
    later = [with_(b, first_sample=b.first_sample + 10_000) for b in shot]  # the shot again, after a gap
    items: list[SampleBatch | str] = [*shot, *(["arrays differ in length"] if break_ == "unreadable" else []), *later]
    decisions = run(kind, items)
    standing: dict[str, set[str]] = {}
    edges = []
    for d in decisions:
        loops = standing.setdefault(d.event.element, set())
        if d.event.operate and not loops:
            edges.append(("trip", d.event.element, d.sample))
        (loops.update if d.event.operate else loops.difference_update)(d.event.loops)
        if not d.event.operate and not loops:
            edges.append(("reset", d.event.element, d.sample))
    zone1 = [e for e in edges if e[1].endswith("zone1")]
    assert [e[0] for e in zone1] == ["trip", "reset", "trip"], edges
    assert zone1[1][2] == later[0].first_sample  # released where the stream came back
    assert zone1[2][2] - later[0].first_sample == zone1[0][2]  # the replayed shot trips at the same sample
