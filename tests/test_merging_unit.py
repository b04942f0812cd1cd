"""The lab's merging unit (grid_sim.merging_unit): stream batches -> 9-2 frames with their departure instants."""

from __future__ import annotations

import numpy as np
import pytest

from grid_sim.merging_unit import MergingUnit
from iq_common.iec61850 import sv

FS = 4000.0


def _mu(profile: str = "9-2LE", delay_s: float = 0.004) -> MergingUnit:
    cfg = sv.SvConfig(sv_id="IQLAB_MU01", src_mac="02:00:00:00:00:01", profile=profile, f_hz=50.0,
                      smp_synch=2)
    return MergingUnit(sv.SvEncoder(cfg), sv.profile_rate_hz(profile, 50.0), delay_s=delay_s)


def _wave(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = k[:, None] / FS
    shift = np.array([0.0, -2 * np.pi / 3, 2 * np.pi / 3])
    return 180e3 * np.cos(2 * np.pi * 50 * t + shift), 1.1e3 * np.cos(2 * np.pi * 50 * t + shift - 1.2)


@pytest.mark.parametrize("profile, batch", [("9-2LE", 4), ("9-2LE", 7), ("61869-9", 5), ("61869-9", 4)])
def test_frames_carry_every_sample_once_in_order_at_its_pace_whatever_the_batches(profile: str, batch: int) -> None:
    mu = _mu(profile)
    fs = sv.profile_rate_hz(profile, 50.0)
    k_all = np.arange(3990, 3990 + 8 * batch * 3)  # over the wrap
    frames = []
    t0 = 10**12
    for j in range(0, k_all.size, batch):
        k = k_all[j:j + batch]
        v, i = _wave(k * FS / fs)
        frames += mu.frames(int(k[0]), v, i, 0, now_ns=t0 + round((k[-1] + 1) * 1e9 / fs))
    decoded = [sv.decode_sv(f.frame) for f in frames]
    cnt = [a.smp_cnt for d in decoded for a in d.asdus]
    n_sent = len(cnt)
    assert cnt == [int(k) % int(fs) for k in k_all[:n_sent]]
    assert k_all.size - n_sent < mu.asdus  # only an incomplete last frame waits
    # Values within one quantisation step (1 mA, 10 mV) of the stream.
    values = np.stack([a.values for d in decoded for a in d.asdus])
    v_back, i_back = sv.from_counts(values)
    v, i = _wave(k_all[:n_sent] * FS / fs)
    assert np.abs(v_back - v).max() <= 0.005 + 1e-9 and np.abs(i_back - i).max() <= 0.0005 + 1e-9
    # Departures at the stream's own pace: one frame period apart, the first delay_s after its samples.
    due = np.array([f.due_ns for f in frames])
    np.testing.assert_array_equal(np.diff(due), [round((b.last_sample + 1) * 1e9 / fs) - round((a.last_sample + 1) * 1e9 / fs)
                                                 for a, b in zip(frames, frames[1:])])
    assert mu.late_frames == 0


def test_quality_overflow_and_the_test_flag_reach_the_frames() -> None:
    mu = _mu()
    k = np.arange(8)
    v, i = _wave(k)
    i[3, 0] = 3e9  # beyond INT32 at 1 mA
    frames = mu.frames(0, v, i, 1 << 11, now_ns=0)
    asdus = [sv.decode_sv(f.frame) for f in frames]
    assert all(d.simulation for d in asdus)
    q = np.stack([d.asdus[0].quality for d in asdus])
    assert (q & (1 << 11)).all()
    overflowed = (q & (1 << 2)) != 0
    assert overflowed[3].tolist() == [True, False, False, True, False, False, False, False]  # IA and IN = ΣI
    assert (q[3, [0, 3]] & 0b11 == 0b11).all() and not overflowed[np.arange(8) != 3].any()  # questionable


def test_a_stream_at_another_rate_than_the_profiles_is_refused() -> None:
    cfg = sv.SvConfig(sv_id="MU", src_mac="02:00:00:00:00:01")
    with pytest.raises(ValueError, match="needs 4000 Hz"):
        MergingUnit(sv.SvEncoder(cfg), 5000.0)
