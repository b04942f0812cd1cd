"""StreamGuard: what reaches a relay element, and when the element counts as blocked."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from iq_relay.guard import QUALITY_INVALID, QUALITY_QUESTIONABLE, QUALITY_TEST, StreamGuard, Verdict
from iq_relay.stream import SampleBatch

N = 5  # samples per batch
REARM = 200  # two cycles at 5 kHz


def batch(first: int, *, n: int = N, quality: int = 0, rate: float = 5000.0, sv_id: str = "MU01",
          conf_rev: int = 1, value: float = 1.0) -> SampleBatch:
    v = np.full((n, 3), value)
    return SampleBatch(sv_id=sv_id, conf_rev=conf_rev, first_sample=first, sample_rate_hz=rate,
                       stamp_ns=first * 200_000, quality=quality, v=v, i=v.copy())


def feed_good(guard: StreamGuard, first: int, count: int) -> int:
    for k in range(count):
        d = guard.judge(batch(first + k * N), 0.0)
        assert d.verdict is Verdict.PROCESS
    return first + count * N


def test_fresh_stream_is_blocked_until_the_memory_is_full() -> None:
    guard = StreamGuard(rearm_samples=REARM)
    decisions = [guard.judge(batch(k * N), 0.0) for k in range(REARM // N + 1)]
    assert all(d.verdict is Verdict.PROCESS for d in decisions)
    assert all(d.blocked for d in decisions[: REARM // N - 1])
    assert not decisions[-1].blocked and decisions[-1].reason == ""


@pytest.mark.parametrize("bad, verdict, words", [
    (dict(value=float("nan")), Verdict.RESET_AND_DROP, "NaN"),
    (dict(value=float("inf")), Verdict.RESET_AND_DROP, "Inf"),
    (dict(quality=QUALITY_INVALID), Verdict.RESET_AND_DROP, "invalid"),
    (dict(quality=QUALITY_QUESTIONABLE), Verdict.RESET_AND_DROP, "questionable"),
    (dict(rate=4800.0), Verdict.RESET_AND_PROCESS, "sampling rate changed"),
    (dict(sv_id="MU02"), Verdict.RESET_AND_PROCESS, "sv_id"),
    (dict(conf_rev=2), Verdict.RESET_AND_PROCESS, "conf_rev"),
])
def test_each_fault_blocks_then_rearms_after_rearm_samples(bad: dict, verdict: Verdict, words: str) -> None:
    guard = StreamGuard(rearm_samples=REARM)
    nxt = feed_good(guard, 0, 100)
    d = guard.judge(batch(nxt, **bad), 0.0)
    assert d.verdict is verdict and d.blocked and words in d.reason
    start = nxt + N if verdict is Verdict.RESET_AND_DROP else nxt
    later = [guard.judge(batch(nxt + N + k * N, **({} if verdict is Verdict.RESET_AND_DROP else bad)), 0.0)
             for k in range(REARM // N + 1)]
    armed_at = [k for k, x in enumerate(later) if not x.blocked][0]
    assert (nxt + N + armed_at * N + N) - start >= REARM  # never re-armed before REARM good samples
    assert all(x.verdict is Verdict.PROCESS for x in later)


def test_gap_restarts_the_element_on_the_new_data() -> None:
    guard = StreamGuard(rearm_samples=REARM)
    nxt = feed_good(guard, 0, 100)
    d = guard.judge(batch(nxt + 3 * N), 0.0)
    assert d.verdict is Verdict.RESET_AND_PROCESS and d.blocked
    assert f"samples {nxt}..{nxt + 3 * N - 1} missing" in d.reason


def test_repeat_is_dropped_and_the_counter_does_not_move() -> None:
    guard = StreamGuard(rearm_samples=REARM)
    nxt = feed_good(guard, 0, 100)
    d = guard.judge(batch(nxt - N), 0.0)
    assert d.verdict is Verdict.RESET_AND_DROP and "repeated" in d.reason
    assert guard.judge(batch(nxt), 0.0).verdict is Verdict.PROCESS  # the stream goes on where it was


def test_test_flag_is_passed_on_not_blocked() -> None:
    guard = StreamGuard(rearm_samples=REARM)
    nxt = feed_good(guard, 0, 100)
    d = guard.judge(batch(nxt, quality=QUALITY_TEST), 0.0)
    assert d.verdict is Verdict.PROCESS and d.test and not d.blocked


def test_stall_is_reported_once_and_continuous_data_goes_on() -> None:
    guard = StreamGuard(rearm_samples=REARM, stall_timeout_s=0.1)
    nxt = feed_good(guard, 0, 100)
    assert guard.check_stall(0.05) is None
    reason = guard.check_stall(0.2)
    assert reason is not None and "stalled" in reason and guard.stalled
    assert guard.check_stall(0.3) is None
    # The queued, continuous samples arrive: the element's memory is still one signal.
    d = guard.judge(batch(nxt), 0.4)
    assert d.verdict is Verdict.PROCESS and not d.blocked and not guard.stalled


def test_stall_followed_by_a_gap_restarts_the_element() -> None:
    guard = StreamGuard(rearm_samples=REARM, stall_timeout_s=0.1)
    nxt = feed_good(guard, 0, 100)
    assert guard.check_stall(0.2) is not None
    d = guard.judge(batch(nxt + 50 * N), 0.4)
    assert d.verdict is Verdict.RESET_AND_PROCESS and d.blocked and "gap" in d.reason


@pytest.mark.parametrize("kwargs", [dict(rearm_samples=0), dict(rearm_samples=10, stall_timeout_s=-0.1),
                                    dict(rearm_samples=10, stall_timeout_s=float("nan"))])
def test_bad_settings_are_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        StreamGuard(**kwargs)


mutation = st.sampled_from(["good", "nan", "invalid", "questionable", "test", "gap", "repeat", "rate", "short"])


@given(st.lists(mutation, min_size=1, max_size=120))
def test_fuzzed_streams_never_feed_bad_values_or_repeats(mutations: list[str]) -> None:
    """Whatever the stream does, the element only ever sees finite, valid, new, continuous samples
    between resets, and is reported blocked for REARM samples after every fault."""
    guard = StreamGuard(rearm_samples=REARM)
    nxt, fed_until, good_since = 0, None, None
    for m in mutations:
        kw: dict = {}
        first = nxt
        if m == "nan":
            kw = dict(value=float("nan"))
        elif m in ("invalid", "questionable"):
            kw = dict(quality=QUALITY_INVALID if m == "invalid" else QUALITY_QUESTIONABLE)
        elif m == "test":
            kw = dict(quality=QUALITY_TEST)
        elif m == "gap":
            first = nxt + 7
        elif m == "repeat":
            first = max(0, nxt - N)
        elif m == "rate":
            kw = dict(rate=4000.0)
        elif m == "short":
            kw = dict(n=1)
        b = batch(first, **kw)
        d = guard.judge(b, 0.0)
        if d.verdict is not Verdict.RESET_AND_DROP:
            assert np.isfinite(b.v).all() and (b.quality & 0b11) == 0
            if d.verdict is Verdict.RESET_AND_PROCESS:
                fed_until, good_since = None, b.first_sample
            assert fed_until is None or b.first_sample == fed_until  # continuous between resets
            fed_until = b.end_sample
            good_since = b.first_sample if good_since is None else good_since
            if not d.blocked:
                assert b.end_sample - good_since >= REARM
        else:
            fed_until, good_since = None, None
        if m != "repeat" or first == nxt:
            nxt = max(nxt, b.end_sample)


def test_unreadable_message_restarts_the_element_on_the_next_good_batch() -> None:
    guard = StreamGuard(rearm_samples=REARM)
    nxt = feed_good(guard, 0, 100)
    guard.reject("arrays differ in length")
    d = guard.judge(batch(nxt + N), 0.0)  # the unreadable batch held samples nxt..nxt+N-1
    assert d.verdict is Verdict.RESET_AND_PROCESS and d.blocked


def test_zero_stall_timeout_disables_stall_supervision() -> None:
    guard = StreamGuard(rearm_samples=REARM, stall_timeout_s=0.0)
    feed_good(guard, 0, 10)
    assert guard.check_stall(1e6) is None
