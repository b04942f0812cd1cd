"""Fault sweep and study wall times, command start-up and offline replay speed, one JSON object a line.

    scripts/bench sweep [--part all|full|command|design|scaling|startup|replay] [--workers N] [--out DIR]
                        [--bag BAG] [--cases N] [--scaling-cases N]

sweep.full: the full SPEC §1 matrix (162 cases, both relays) on the offline
path from an empty directory, no report (goal, issue 6: ≤ 30 s on the lab's
2-core machine); the report's own time on a second line. The machine's load
average is printed with each figure: other work on the two cores slows it.

replay.offline_x_realtime: a recorded bag (--bag, or one case recorded now
through the live graph) read back, decoded and fed to the three relays with
RelayChannel in this process in REBATCH_SAMPLES-sample batches (what
`scripts/replay --batch-samples` does; the relays are chunk invariant), as
simulated seconds per wall second (goal ≥ 50×); also as recorded, one feed per 1 ms batch.
It is the relays' and the reader's share only: the live replay figure, through
DDS, comes from the replay node (scripts/replay) and its benchmark.

sweep.command: `scripts/sweep --no-report` on the default matrix, end to end
as a user runs it (start-up, worker start, 162 cases; goal, issue 16: ≤ 6 s).

study.design: a --cases (10 000) case Latin-hypercube design over the GFM,
network, fault and relay dimensions (DESIGN below) on a local Dask cluster of
2 single-threaded workers: cases/s, wall time (goal ≤ 10 min) and each
worker's peak resident memory.

study.scaling: the first --scaling-cases cases of the same design on a
cluster of 1 worker, then of 2: the ratio of their rates.

startup: `scripts/simulate` of one 0.5 s case end to end, and where its time
goes (goal ≤ 1.5 s): the environment scripts, the imports, the simulation.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]
for _pkg in ("iq_common", "grid_sim", "iq_relay", "iq_lab"):
    if str(_ROOT / "ros_ws" / "src" / _pkg) not in sys.path:
        sys.path.insert(0, str(_ROOT / "ros_ws" / "src" / _pkg))

from iq_lab.sweep import SweepSpec, cases, run_sweep  # noqa: E402

GOAL_SWEEP_S = 30.0
GOAL_COMMAND_S = 6.0
GOAL_DESIGN_S = 600.0
GOAL_STARTUP_S = 1.5
GOAL_REPLAY_X = 50.0
# The design of study.design: the dimensions the issue names, each over its whole valid range but the
# pre-fault flow and the line length, kept where a load flow exists for every other value drawn (1 pu over
# 300 km behind SIR_g 10 has none; such points are rows that say so, and would only time the refusal).
DESIGN = {"method": "lhs", "seed": 16, "dimensions": {
    "source": ["GFM1", "GFM2"], "i_limit_pu": [1.05, 2.0], "vi_x_over_r": [0.5, 20.0], "vi_gain_scale": [0.25, 4.0],
    "vi_time_constant_ms": [0.1, 5.0], "current_bw_rad_s": [1500.0, 8000.0], "voltage_bw_rad_s": [300.0, 3000.0],
    "droop_mp": [0.005, 0.1], "gfm_frt": [True, False], "sir_s": [0.05, 3.0], "sir_g": [0.05, 3.0],
    "p_prefault_pu": [-0.8, 1.0], "line_length_km": [50.0, 200.0], "fault_type": ["ABCG", "ABC", "AG", "BC", "BCG"],
    "m_f": [0.05, 0.99], "r_f_ohm": [0.0, 20.0], "inception_deg": [0.0, 360.0], "td21_k": [1.0, 2.0],
    "td21_t_trip_ms": [5.0, 15.0], "td21_e_th_vs": [90.0, 360.0], "quad_r_lg_ohm": [15.0, 45.0],
    "quad_r_ll_ohm": [25.0, 65.0]}}
REBATCH_SAMPLES = 500  # 100 ms: what an offline replay may feed at once
# 5 s recorded (fault in the last 0.3 s): long enough that the bag's fixed reading cost is not the figure.
REPLAY_CASE = ("--source", "GFM2", "--fault", "ABCG", "--mf", "0.7", "--rf", "5", "--prefault", "4.7",
               "--duration", "5")


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def bench_sweep(workers: int, out: Path) -> None:
    spec = SweepSpec()
    load = _load()
    start = time.perf_counter()
    results = run_sweep(spec, out, workers=workers, progress=False)
    wall = time.perf_counter() - start
    print(json.dumps({"bench": "sweep.full", "cases": len(cases(spec)), "rows": sum(1 for _ in results.open()) - 1,
                      "workers": workers, "wall_s": round(wall, 2), "goal_s": GOAL_SWEEP_S,
                      "met": wall <= GOAL_SWEEP_S, "load_avg_1min_before": load, "load_avg_1min_after": _load()}),
          flush=True)
    from iq_lab.report import write_report

    start = time.perf_counter()
    write_report(results, out)
    print(json.dumps({"bench": "sweep.report", "wall_s": round(time.perf_counter() - start, 2),
                      "load_avg_1min": _load()}), flush=True)


def bench_command(out: Path) -> None:
    """The default sweep as a user types it (no report): start-up, workers and all."""
    load = _load()
    start = time.perf_counter()
    done = subprocess.run([str(_ROOT / "scripts" / "sweep"), "--out", str(out), "--no-report"],
                          capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"scripts/sweep failed: {done.stderr[-2000:]}")
    print(json.dumps({"bench": "sweep.command", "cases": 162, "wall_s": round(wall, 2), "goal_s": GOAL_COMMAND_S,
                      "met": wall <= GOAL_COMMAND_S, "load_avg_1min_before": load}), flush=True)


def _cluster_run(study, out: Path, workers: int) -> dict:
    """The study on a fresh LocalCluster of `workers` single-threaded processes: rate, wall, peak RSS."""
    import resource

    from distributed import Client, LocalCluster

    from iq_lab.study import run_study

    start = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        run = run_study(study, out, scheduler=cluster.scheduler_address, progress=sys.stderr.isatty())
        # ru_maxrss: the worker process's peak resident set, in KiB on Linux.
        peaks = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    wall = time.perf_counter() - start
    return {"cases": run.cases, "rows": run.rows, "workers": workers, "wall_s": round(wall, 1),
            "cases_per_s": round(run.cases / wall, 1), "peak_rss_mib_per_worker":
                sorted(round(kib / 1024.0, 1) for kib in peaks.values())}


def _design(n: int):
    from iq_lab.design import study_from_mapping

    return study_from_mapping({"design": {**DESIGN, "n": n}})


def bench_design(n: int, out: Path) -> None:
    from collections import Counter

    from iq_lab.study import read_study_rows

    load = _load()
    figures = _cluster_run(_design(n), out, 2)
    refused = Counter(r["status"] != "ok" for r in read_study_rows(out) if r["element"] == "td21.zone1"
                      and r["relay"] == "td21_time")
    print(json.dumps({"bench": "study.design", **figures, "goal_s": GOAL_DESIGN_S,
                      "met": figures["wall_s"] <= GOAL_DESIGN_S, "not_simulated_cases": refused[True],
                      "load_avg_1min_before": load}), flush=True)


def bench_scaling(n: int, out: Path) -> None:
    from iq_lab.design import Study

    design = _design(max(n, 1))
    study = Study(design.points[:n], design.duration_s)
    one = _cluster_run(study, out / "one", 1)
    two = _cluster_run(study, out / "two", 2)
    print(json.dumps({"bench": "study.scaling", "cases": n, "one_worker": one, "two_workers": two,
                      "ratio_2_over_1": round(two["cases_per_s"] / one["cases_per_s"], 2),
                      "load_avg_1min": _load()}), flush=True)


def bench_startup(out: Path, runs: int = 3) -> None:
    """scripts/simulate of one 0.5 s case, end to end, and its parts (the best of `runs`)."""
    env_only = [str(_ROOT / "scripts" / "lib" / "python"), "-c", "pass"]
    imports = [str(_ROOT / "scripts" / "lib" / "python"), "-X", "importtime", "-c", "import grid_sim.simulate"]
    whole = [str(_ROOT / "scripts" / "simulate"), "--source", "GFM2", "--duration", "0.5", "--out",
             str(out / "run.npz")]
    out.mkdir(parents=True, exist_ok=True)

    def best(cmd: list[str]) -> float:
        times = []
        for _ in range(runs):
            start = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, timeout=300)
            times.append(time.perf_counter() - start)
        return min(times)

    total, env = best(whole), best(env_only)
    done = subprocess.run(imports, check=True, capture_output=True, text=True, timeout=300)
    cumulative = {}
    for line in done.stderr.splitlines():  # "import time: self [us] | cumulative | imported package"
        parts = [p.strip() for p in line.split("|")]
        if len(parts) == 3 and parts[1].isdigit():
            cumulative[parts[2]] = int(parts[1]) / 1e6
    top = {name: round(cumulative[name], 3) for name in ("numba", "scipy", "numpy", "grid_sim.emt", "grid_sim.simulate")
           if name in cumulative}
    print(json.dumps({"bench": "startup.simulate", "wall_s": round(total, 2), "goal_s": GOAL_STARTUP_S,
                      "met": total <= GOAL_STARTUP_S, "environment_and_interpreter_s": round(env, 2),
                      "imports_s": top, "load_avg_1min": _load()}), flush=True)


def record_bag(out: Path) -> Path:
    """One case through the live graph, recorded (max pacing): the bag a replay would read."""
    subprocess.run([sys.executable, "-m", "iq_lab.graph", "--open-loop", "--out", str(out), *REPLAY_CASE],
                   check=True, capture_output=True, timeout=600)
    return out / "bag"


def _feed_all(batches: list, fs_hz: float) -> float:
    """Wall time of one pass of the batches through fresh channels of the graph's three relays."""
    from iq_relay.channel import RelayChannel
    from iq_relay.launch import DEFAULT_RELAYS

    channels = [RelayChannel(r.kind, r.params, fs_hz=fs_hz) for r in DEFAULT_RELAYS]
    start = time.perf_counter()
    for batch in batches:
        for channel in channels:
            channel.feed(batch)
    return time.perf_counter() - start


def bench_replay(bag: Path, passes: int = 5) -> None:
    from iq_common import topics
    from iq_relay.bag import load_bag
    from iq_relay.stream import batch_from_cdr

    from iq_relay.nodes.replay import bag_items

    def read() -> list:
        records = [r for r in load_bag(bag).records if r.topic == topics.SAMPLED_VALUES]
        return [batch_from_cdr(r.data) for r in records]

    def read_joined() -> list:
        """What the replay node reads: the bag, its batches joined to REBATCH_SAMPLES on their bytes."""
        return [batch_from_cdr(item.data) for item in bag_items(bag, [], REBATCH_SAMPLES)
                if item.topic == topics.SAMPLED_VALUES]

    batches = read()  # warm: imports, type support, compiled kernels
    fs = batches[0].sample_rate_hz
    _feed_all(batches, fs)
    load = _load()
    read_s, joined_read_s, relays_s, rebatched_s = [], [], [], []
    for _ in range(passes):  # the best pass: the least disturbed by other load
        start = time.perf_counter()
        read()
        read_s.append(time.perf_counter() - start)
        start = time.perf_counter()
        joined = read_joined()
        joined_read_s.append(time.perf_counter() - start)
        relays_s.append(_feed_all(batches, fs))
        rebatched_s.append(_feed_all(joined, fs))
    simulated_s = sum(b.n for b in batches) / fs
    x = simulated_s / (min(joined_read_s) + min(rebatched_s))
    print(json.dumps({"bench": "replay.offline_x_realtime", "bag": str(bag), "batches": len(batches),
                      "samples_per_batch": batches[0].n, "rebatched_samples": REBATCH_SAMPLES,
                      "simulated_s": simulated_s, "read_join_s": round(min(joined_read_s), 4),
                      "relays_rebatched_s": round(min(rebatched_s), 4),
                      "read_decode_as_recorded_s": round(min(read_s), 4),
                      "x_realtime": round(x, 1), "goal_x": GOAL_REPLAY_X, "met": x >= GOAL_REPLAY_X,
                      "as_recorded_x_realtime": round(simulated_s / (min(read_s) + min(relays_s)), 1),
                      "load_avg_1min": load,
                      "note": "offline: read, decode and the 3 relays in this process, fed in "
                              f"{REBATCH_SAMPLES}-sample batches (as_recorded: one feed per 1 ms batch); "
                              "the live figure through DDS comes from the replay node (scripts/bench replay)"}),
          flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(prog="bench sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="sweep workers (default: cores)")
    parser.add_argument("--out", type=Path, default=None, help="keep the sweep and its report here (must be empty)")
    parser.add_argument("--bag", type=Path, default=None, help="bag to replay (default: record one case now)")
    parser.add_argument("--skip-replay", action="store_true", help="only the sweep (with --part all)")
    parser.add_argument("--part", choices=("all", "full", "command", "design", "scaling", "startup", "replay"),
                        default="all", help="which figures (default: all)")
    parser.add_argument("--cases", type=int, default=10_000, help="cases of the study.design run (default 10 000)")
    parser.add_argument("--scaling-cases", type=int, default=400,
                        help="cases of each study.scaling run (default 400)")
    args = parser.parse_args()
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    if args.out is not None and args.out.exists() and any(args.out.iterdir()):
        parser.error(f"--out {args.out} is not empty (the benchmark times a sweep from scratch)")
    if args.bag is not None and not args.bag.exists():
        parser.error(f"--bag {args.bag} does not exist")
    parts = {args.part} if args.part != "all" else {"full", "command", "design", "scaling", "startup", "replay"}
    if args.skip_replay:
        parts.discard("replay")
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        root = args.out or Path(tmp)
        if "full" in parts:
            bench_sweep(args.workers, root / "sweep")
        if "command" in parts:
            bench_command(root / "command")
        if "startup" in parts:
            bench_startup(root / "startup")
        if "scaling" in parts:
            bench_scaling(args.scaling_cases, root / "scaling")
        if "design" in parts:
            bench_design(args.cases, root / "design")
        if "replay" in parts:
            bench_replay(args.bag or record_bag(Path(tmp) / "replay"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
