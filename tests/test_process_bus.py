"""The IED's process-bus input (iq_relay.process_bus): 9-2 ASDUs in arrival order -> the relays' sample batches.

Every kind of trouble of a real SV stream must reach the stream guard as the guard knows it (a gap in
first_sample, a changed conf_rev, a quality, the test flag) or be dropped and counted (duplicates, late
samples), never fed twice and never renumbered silently.
"""

from __future__ import annotations

import numpy as np
import pytest

from iq_relay.guard import QUALITY_INVALID, QUALITY_TEST, StreamGuard, Verdict
from iq_relay.process_bus import SvAssembler, combine_quality

RATE = 4000.0  # 9-2LE at 50 Hz
EPOCH = 1_765_000_000 * 10**9  # a whole second, as the lab's epochs are


def _counts(k: np.ndarray) -> np.ndarray:
    """Counts of samples k: distinct per sample and channel, IA IB IC IN UA UB UC UN."""
    k = np.asarray(k, dtype=np.int64)
    return np.stack([k * 10 + c for c in range(8)], axis=1).astype(np.int32)


def _feed(asm: SvAssembler, ks, *, per_frame: int = 1, conf_rev: int = 1, quality: int = 0, simulation=False,
          clock_offset_ns: int = 0, wrap: int = 4000, sv_id: str = "MU01"):
    """Frames of samples ks (their plant counters), each received at its sample time plus 0.3 ms."""
    out = []
    ks = list(ks)
    for j in range(0, len(ks), per_frame):
        chunk = np.array(ks[j:j + per_frame])
        now = EPOCH + round(int(chunk[-1]) * 1e9 / RATE) + 300_000 + clock_offset_ns
        out += asm.feed(sv_id=sv_id, smp_cnt=chunk % wrap, conf_rev=conf_rev, values=_counts(chunk),
                        quality=np.full((len(chunk), 8), quality, np.uint32), simulation=simulation, now_ns=now)
    return out


def _samples(batches) -> list[int]:
    return [b.first_sample + j for b in batches for j in range(b.n)]


@pytest.mark.parametrize("per_frame", [1, 2, 3])
def test_a_continuous_stream_over_the_wrap_gives_the_plants_counter_and_values(per_frame: int) -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    ks = range(3990, 8030)  # over the wraps at 4000 and 8000
    batches = _feed(asm, ks, per_frame=per_frame) + asm.flush()
    assert _samples(batches) == list(ks)
    assert all(b.n == 4 for b in batches[:-1])
    v = np.concatenate([b.v for b in batches])
    i = np.concatenate([b.i for b in batches])
    k = np.arange(3990, 8030)
    np.testing.assert_allclose(i[:, 0], (k * 10) * 1e-3)  # IA in 1 mA
    np.testing.assert_allclose(v[:, 2], (k * 10 + 6) * 1e-2)  # UC in 10 mV
    assert batches[0].stamp_ns == EPOCH + round(3990 * 1e9 / RATE)
    assert asm.stats.gaps == asm.stats.duplicates == 0


@pytest.mark.parametrize("offset_ms", [-5, 0, 40])
def test_the_first_sample_is_placed_on_the_clock_even_when_the_clock_is_a_little_off(offset_ms: int) -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    batches = _feed(asm, range(12_345, 12_353), clock_offset_ns=offset_ms * 1_000_000)
    assert _samples(batches) == list(range(12_345, 12_353))


def test_a_gap_ends_the_batch_and_the_guard_blocks_on_it() -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    ks = list(range(0, 10)) + list(range(13, 30))
    batches = _feed(asm, ks) + asm.flush()
    assert _samples(batches) == ks
    assert asm.stats.gaps == 1 and asm.stats.missing_samples == 3
    guard = StreamGuard(rearm_samples=8, stall_timeout_s=0.0)
    verdicts = [guard.judge(b, 0.0) for b in batches]
    after_gap = next(j for j, b in enumerate(batches) if b.first_sample == 13)
    assert "gap" in verdicts[after_gap].reason and verdicts[after_gap].blocked


@pytest.mark.parametrize("bad", ["duplicate", "late"])
def test_duplicates_and_late_samples_are_dropped_and_counted_never_fed_twice(bad: str) -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    ks = list(range(0, 10)) + ([9] if bad == "duplicate" else [7]) + list(range(10, 20))
    batches = _feed(asm, ks) + asm.flush()
    assert _samples(batches) == list(range(20))
    assert asm.stats.duplicates == 1 and asm.stats.gaps == 0
    assert ("duplicate" if bad == "duplicate" else "2 samples late") in asm.stats.notes[-1]


def test_a_conf_rev_change_starts_a_new_batch_that_the_guard_blocks() -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    batches = _feed(asm, range(0, 6)) + _feed(asm, range(6, 12), conf_rev=2) + asm.flush()
    assert [b.conf_rev for b in batches] == [1, 1, 2, 2]
    assert [b.first_sample for b in batches] == [0, 4, 6, 10]
    guard = StreamGuard(rearm_samples=4, stall_timeout_s=0.0)
    decisions = [guard.judge(b, 0.0) for b in batches]
    assert decisions[2].verdict is not Verdict.PROCESS or decisions[2].blocked
    assert "conf_rev" in decisions[2].reason and asm.stats.conf_rev_changes == 1


def test_quality_and_the_simulate_bit_reach_the_batch_and_split_it() -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    batches = (_feed(asm, range(0, 6)) + _feed(asm, range(6, 8), quality=QUALITY_INVALID)
               + _feed(asm, range(8, 12), simulation=True) + asm.flush())
    assert [(b.first_sample, b.n, b.quality) for b in batches] == [
        (0, 4, 0), (4, 2, 0), (6, 2, QUALITY_INVALID), (8, 4, QUALITY_TEST)]
    guard = StreamGuard(rearm_samples=2, stall_timeout_s=0.0)
    d = [guard.judge(b, 0.0) for b in batches]
    assert d[2].blocked and "invalid" in d[2].reason
    assert d[3].test


def test_combined_quality_is_the_worst_validity_with_every_detail_bit() -> None:
    words = np.array([0, 0b11 | 1 << 4, 0b01 | 1 << 9, 1 << 11], np.uint32)
    assert combine_quality(words) == 0b01 | 1 << 4 | 1 << 9 | 1 << 11
    assert combine_quality(np.array([0, 0b11], np.uint32)) == 0b11
    assert combine_quality(np.zeros(8, np.uint32)) == 0


def test_a_long_silence_or_a_restart_places_the_counter_on_the_clock_again() -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    # 0.7 s of silence (more than half the wrap): the step modulo the wrap cannot be trusted.
    batches = _feed(asm, range(0, 8)) + _feed(asm, range(2800, 2808)) + asm.flush()
    assert _samples(batches) == list(range(8)) + list(range(2800, 2808))
    assert asm.stats.realigned == 1 and asm.stats.gaps == 1


def test_a_sample_before_the_epoch_or_a_smpcnt_beyond_the_wrap_is_dropped_with_a_note() -> None:
    asm = SvAssembler(RATE, 4, epoch_ns=EPOCH)
    out = asm.feed(sv_id="MU01", smp_cnt=[100], conf_rev=1, values=_counts(np.array([100])),
                   quality=np.zeros((1, 8), np.uint32), simulation=False, now_ns=EPOCH - 2 * 10**9)
    assert out == [] and asm.pending == 0 and "before the epoch" in asm.stats.notes[-1]
    asm.feed(sv_id="MU01", smp_cnt=[4000], conf_rev=1, values=_counts(np.array([1])),
             quality=np.zeros((1, 8), np.uint32), simulation=False, now_ns=EPOCH)
    assert "outside 0..3999" in asm.stats.notes[-1] and asm.pending == 0


def test_settings_out_of_range_are_refused() -> None:
    for kwargs in (dict(sample_rate_hz=0.0, batch_samples=4), dict(sample_rate_hz=RATE, batch_samples=0),
                   dict(sample_rate_hz=RATE, batch_samples=4, wrap=1)):
        with pytest.raises(ValueError):
            SvAssembler(**kwargs)
