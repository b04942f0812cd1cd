"""Process-bus benchmark: the wire as a test set sees it, from the capture's timestamps alone.

    scripts/bench process-bus [--runs 3] [--duration 5] [--relays FILE] [--rt-priority N] [--profile 9-2LE]

Each run is `scripts/run --process-bus --open-loop --pcap` of the lab's default fault case (GFM2, ABCG,
m_f 0.7, R_f 5 ohm; the duration stretched so the stream runs for --duration s) on the loopback
interface. From each run's capture:

- SV departure: frame k of the stream is ideally at t_0 + k / rate; the lateness of each frame is its
  capture time minus that, less the run's smallest (the ideal line through the earliest frame). p50,
  p99, max over all runs;
- frames lost: the samples of the stream (its recorded length) that no captured frame carries;
- trip transfer: for each operate event of a relay (its deciding sample k, from the run's bag), the
  capture time of the first GOOSE message of that relay's control block that announces a new state
  (sqNum 0) after the SV frame carrying sample k, minus that frame's capture time. p50 and p99 over
  all trips, and their number.

Every figure is one JSON object a line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

from _procs import own_domain  # noqa: E402
from iq_common.iec61850 import sv  # noqa: E402
from iq_common.iec61850.goose import decode_goose  # noqa: E402
from iq_common.iec61850.link import ETHERTYPE_SV, ethertype_of  # noqa: E402
from iq_common.iec61850.pcap import read_frames  # noqa: E402
from iq_common.iec61850.trip_blocks import trip_block  # noqa: E402


def _one_run(out: Path, args: argparse.Namespace) -> dict:
    pcap = out / "bus.pcapng"
    cmd = [sys.executable, "-m", "iq_lab.graph", "--process-bus", "--open-loop", "--pcap", str(pcap),
           "--profile", args.profile, "--duration", str(args.duration), "--out", str(out / "run")]
    if args.relays:
        cmd += ["--relays", str(args.relays)]
    if args.rt_priority is not None:
        cmd += ["--rt-priority", str(args.rt_priority)]
    with own_domain() as env:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    if done.returncode != 0:
        raise SystemExit(f"process-bus: the run failed:\n{done.stderr[-3000:]}")
    sv_t, goose = [], []
    for f in read_frames(pcap):
        if ethertype_of(f.frame) == ETHERTYPE_SV:
            frame = sv.decode_sv(f.frame)
            sv_t += [f.t_ns] * len(frame.asdus)
        else:
            goose.append((f.t_ns, decode_goose(f.frame)))
    from iq_relay.bag import decode_message, read_bag

    trips, n_samples = [], 0
    for r in read_bag(out / "run" / "bag", on_damage=lambda exc: None):
        if r.topic == "/relays/trips":
            m = decode_message(r)
            if m.operate:
                trips.append((m.relay_id, int(m.sample)))
        elif r.topic == "/grid_sim/fault_events":
            m = decode_message(r)
            if m.event == m.EVENT_CASE_END:
                n_samples = int(m.sample)
    rate = sv.profile_rate_hz(args.profile, 50.0)
    t = np.array(sv_t, dtype=np.int64)
    ideal = np.arange(t.size) * (1e9 / rate)
    late = (t - t[0]) - ideal
    late -= late.min()
    refs = {}
    transfer = []
    for relay, sample in trips:
        if sample >= t.size:
            continue
        ref = refs.setdefault(relay, next((g.gocb_ref for _, g in goose if g.go_id == relay), None))
        after = [tg for tg, g in goose if g.gocb_ref == ref and g.sq_num == 0 and tg >= t[sample]]
        if after:
            transfer.append((after[0] - t[sample]) / 1e3)
    return {"late_us": late / 1e3, "lost": max(n_samples - t.size, 0), "samples": n_samples,
            "transfer_us": transfer, "trips": len(trips)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="scripts/bench process-bus", description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--duration", type=float, default=5.0, help="seconds of stream per run")
    p.add_argument("--relays", type=Path, default=None)
    p.add_argument("--rt-priority", type=int, default=None)
    p.add_argument("--profile", default="9-2LE", choices=("9-2LE", "61869-9"))
    args = p.parse_args(argv)
    trip_block("quad", ("quad.zone1",), 0)  # (the naming the runs use)
    late, transfer, lost, samples, trips = [], [], 0, 0, 0
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="iq_pb_") as tmp:
        for k in range(args.runs):
            r = _one_run(Path(tmp) / f"run{k}", args)
            late.append(r["late_us"])
            transfer += r["transfer_us"]
            lost += r["lost"]
            samples += r["samples"]
            trips += r["trips"]
    lat = np.concatenate(late)
    q = lambda x, v: round(float(np.percentile(x, v)), 1)  # noqa: E731
    print(json.dumps({"benchmark": "process_bus.sv_departure", "profile": args.profile, "frames": int(lat.size),
                      "lateness_us": {"p50": q(lat, 50), "p99": q(lat, 99), "max": round(float(lat.max()), 1)}}))
    print(json.dumps({"benchmark": "process_bus.frames_lost", "samples": samples, "lost": lost, "goal": 0}))
    tr = np.array(transfer or [np.nan])
    print(json.dumps({"benchmark": "process_bus.trip_transfer", "trips": len(transfer), "trip_events": trips,
                      "transfer_ms": {"p50": round(q(tr, 50) / 1e3, 2), "p99": round(q(tr, 99) / 1e3, 2)},
                      "goal_p99_ms": 3.0, "wall_s": round(time.monotonic() - started, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
