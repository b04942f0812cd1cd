"""IEC 61850-9-2 SV codec throughput: frames per second encoded and decoded, per profile, one core.

One JSON object a line. The frames carry a 50 Hz fault-like stream (primary values counted as the
9-2LE data set) with a changing quality word; smpCnt runs through its wrap. frames_per_s is the best
pass (the least disturbed by other load on the machine), with the median next to it. Goal (issue 15):
≥ 50 k frames/s encoded on one core, about 12 x the 4000 frames/s of a 9-2LE stream at 50 Hz, so that
the publisher's CPU goes to pacing, not to the codec.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]
if str(_ROOT / "ros_ws" / "src" / "iq_common") not in sys.path:
    sys.path.insert(0, str(_ROOT / "ros_ws" / "src" / "iq_common"))

import numpy as np  # noqa: E402

from iq_common.iec61850.sv import PROFILES, SvConfig, SvEncoder, decode_sv, to_counts  # noqa: E402

FRAMES = 8000  # a pass: 2 s of a 4000 frames/s stream
MIN_SECONDS = 1.0  # per measurement, at least five passes
GOAL_ENCODE_FRAMES_PER_S = 50_000  # issue 15


def inputs(n_frames: int, n_asdu: int, rate_hz: int) -> tuple[np.ndarray, np.ndarray]:
    """values (n_frames, n_asdu, 8) int32 and quality (n_frames, n_asdu, 8) uint32."""
    t = np.arange(n_frames * n_asdu) / rate_hz
    arg = 2 * np.pi * 50.0 * t[:, None] + np.array([0.0, -2 * np.pi / 3, 2 * np.pi / 3])
    v, i = 187_794.0 * np.cos(arg), 2_000.0 * np.cos(arg - 0.3)
    values, _ = to_counts(v, i)
    quality = np.zeros_like(values, dtype=np.uint32)
    quality[len(quality) // 2:] = 1 << 11  # the test bit half way through: the words change
    return values.reshape(n_frames, n_asdu, 8), quality.reshape(n_frames, n_asdu, 8)


def measure(run) -> tuple[float, float]:
    run()  # warm
    rates: list[float] = []
    elapsed = 0.0
    while elapsed < MIN_SECONDS or len(rates) < 5:
        t0 = time.perf_counter()
        run()
        dt = time.perf_counter() - t0
        elapsed += dt
        rates.append(FRAMES / dt)
    return max(rates), float(np.median(rates))


def bench(name: str) -> None:
    """Encode then decode passes of one profile's stream; two JSON lines."""
    cfg = SvConfig(sv_id="IQLAB_MU0101", src_mac="02:00:00:00:00:01", profile=name, vlan_id=0)
    encoder = SvEncoder(cfg)
    assert cfg.smp_rate is not None
    values, quality = inputs(FRAMES, cfg.asdus_per_frame, cfg.smp_rate)
    frames: list[bytes] = []

    def encode() -> None:
        frames.clear()
        for k in range(FRAMES):
            frames.append(encoder.encode(k * cfg.asdus_per_frame, values[k], quality[k]))

    def decode() -> None:
        for f in frames:
            decode_sv(f)

    best_enc, median_enc = measure(encode)
    best_dec, median_dec = measure(decode)
    common = {"benchmark": "sv_codec", "profile": name, "asdus_per_frame": cfg.asdus_per_frame,
              "frame_bytes": encoder.frame_length, "cores": 1}
    print(json.dumps({**common, "direction": "encode", "frames_per_s": round(best_enc),
                      "median_frames_per_s": round(median_enc),
                      "goal_met": bool(best_enc >= GOAL_ENCODE_FRAMES_PER_S)}), flush=True)
    print(json.dumps({**common, "direction": "decode", "frames_per_s": round(best_dec),
                      "median_frames_per_s": round(median_dec)}), flush=True)


def main() -> int:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    for name in PROFILES:
        bench(name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
