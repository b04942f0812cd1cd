"""Replay a recording (MCAP bag, COMTRADE record or SV capture) through the relays, the logger and optionally the recorder.

    scripts/replay PATH [--max | --realtime [--rate N]] [--relays FILE] [--channel-map MAP]
                        [--fault-at SECONDS] [--expect internal|external|none] [--record] [--out DIR]

PATH: a bag directory, an .mcap file, a COMTRADE .cfg (then --channel-map is
needed, e.g. "va=SBUS A V-node,vb=SBUS B V-node,...,ic=SBUS C 25 I-branch"), or
an IEC 61850-9-2 capture (.pcapng, .pcap: its first SV stream, as the IED's
process-bus input takes it; --fault-at counts from its first frame).
The relays are those of --relays (default: the lab's, as in scripts/run); the
comparison table is printed at the end. A COMTRADE record is judged against
the truth given: the inception at --fault-at (default: the record's trigger
time, when it differs from its start) and the expectation --expect; without
an expectation every row is "not judged". The relays' nominal frequency wins
over the .cfg's lf; a warning says when they disagree, and when the waveform's
own frequency disagrees with both. A damaged recording is replayed up to the
damage and the command then exits with code 3.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from iq_common.supervisor import interruptible
from iq_relay.launch import (EXIT_REFUSED, NodeSpec, Relay, consumer_nodes, consumers, prepare_out_dir,
                             run_in_own_domain)
from iq_relay.line import nominal_fs_hz
from iq_relay.settings_file import DEFAULT_RELAYS_FILE, SettingsFileError, load_relays, relays_frequency

# The waveform's frequency agrees with a nominal one within 1 % (EN 50160: 50 Hz ± 1 % for 99.5 % of a year).
FREQUENCY_TOLERANCE = 0.01


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scripts/replay", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("path", type=Path, help="bag directory, .mcap file, COMTRADE .cfg or SV capture (.pcapng, .pcap)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--max", dest="pacing", action="store_const", const="max",
                      help="as fast as the relays keep up (default)")
    pace.add_argument("--realtime", dest="pacing", action="store_const", const="realtime",
                      help="at the original pace × --rate")
    p.set_defaults(pacing="max")
    p.add_argument("--rate", type=float, default=1.0, help="realtime pacing: × real time")
    p.add_argument("--channel-map", default="", help="COMTRADE: va=NAME,...,ic=NAME[,v_scale=K,i_scale=K]")
    p.add_argument("--sample-rate", type=float, default=None,
                   help="COMTRADE: relay rate to resample to, Hz (default: 5000 for 50 Hz relays, 4800 for 60 Hz)")
    p.add_argument("--relays", type=Path, default=DEFAULT_RELAYS_FILE, metavar="FILE",
                   help="the relays and their settings (a ROS 2 parameters file; see scripts/settings)")
    p.add_argument("--fault-at", type=float, default=None, metavar="SECONDS",
                   help="COMTRADE: the fault inception, s from the record's start (default: its trigger time, "
                        "when that differs from its start)")
    p.add_argument("--expect", choices=("internal", "external", "none"), default=None,
                   help="COMTRADE: the relays must trip (internal), must restrain (external), or there is no fault "
                        "(none); without it the rows are 'not judged'")
    p.add_argument("--batch-samples", type=int, default=0,
                   help="join recorded batches into messages of N samples (0: as recorded); decisions do not change")
    p.add_argument("--record", action="store_true", help="record the replay to OUT/bag")
    p.add_argument("--single-process", action="store_true", help="all nodes in this process on one executor")
    p.add_argument("--out", default=None, help="output directory, new or empty (default: out/replay_<time>_<name>)")
    return p


def measured_frequency_hz(x: Any, fs_hz: float) -> float | None:
    """The frequency of a waveform from its rising zero crossings (linear interpolation between samples);
    None when it has fewer than three."""
    import numpy as np

    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    k = np.flatnonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))
    if len(k) < 3:
        return None
    t = k + x[k] / (x[k] - x[k + 1])
    return float((len(t) - 1) / (t[-1] - t[0]) * fs_hz)


def _comtrade_truth(args: argparse.Namespace, relays_f_hz: float) -> tuple[float | None, list[str]]:
    """The inception (s from the start, or None) and the warnings about the record's frequency."""
    from iq_relay.comtrade import ComtradeError, parse_channel_map, read_comtrade

    try:
        record = read_comtrade(args.path)
        v, _ = parse_channel_map(args.channel_map).columns(record)
    except (ComtradeError, OSError) as exc:
        raise ValueError(str(exc)) from None
    cfg = record.config
    duration_s = record.n_samples / record.sample_rate_hz
    trigger_s = (cfg.trigger_ns - cfg.start_ns) / 1e9
    fault_at = args.fault_at
    if fault_at is None and trigger_s > 0.0:
        fault_at = trigger_s
    if fault_at is not None and not (math.isfinite(fault_at) and 0.0 <= fault_at < duration_s):
        raise ValueError(f"--fault-at {fault_at:g} is out of range; allowed: [0, {duration_s:g}) s, the record's length")
    if args.expect in ("internal", "external") and fault_at is None:
        raise ValueError(f"--expect {args.expect} needs the inception: --fault-at SECONDS (the record's trigger "
                         "time is its start)")
    if args.expect == "none" and args.fault_at is not None:
        raise ValueError("--expect none says there is no fault; give no --fault-at with it")
    # The pre-trigger part: before the trigger, else before the given inception, else the whole record.
    end_s = trigger_s if trigger_s > 0.0 else (fault_at if fault_at is not None else duration_s)
    what = "before the trigger" if trigger_s > 0.0 else ("before --fault-at" if fault_at is not None else "whole record")
    measured = measured_frequency_hz(v[:round(end_s * record.sample_rate_hz), 0], record.sample_rate_hz)

    def agrees(a: float, b: float) -> bool:
        return abs(a - b) <= FREQUENCY_TOLERANCE * b

    warnings = []
    seen = "" if measured is None else f"; va's zero crossings ({what}, {end_s:g} s) measure {measured:.2f} Hz"
    if not agrees(relays_f_hz, cfg.f_hz):
        warnings.append(f"the relays are set for {relays_f_hz:g} Hz ({args.relays}), the record's .cfg says lf = "
                        f"{cfg.f_hz:g} Hz: the relays' {relays_f_hz:g} Hz is used{seen}")
    if measured is not None and not agrees(measured, relays_f_hz) and not agrees(measured, cfg.f_hz):
        both = (f"the {relays_f_hz:g} Hz of both the relays and the .cfg's lf" if agrees(relays_f_hz, cfg.f_hz) else
                f"neither the relays' {relays_f_hz:g} Hz nor the .cfg's lf = {cfg.f_hz:g} Hz")
        warnings.append(f"the waveform's frequency, {measured:.2f} Hz (va's zero crossings, {what}), is "
                        + ("not " if agrees(relays_f_hz, cfg.f_hz) else "") + both)
    elif measured is not None and not agrees(measured, relays_f_hz):
        warnings.append(f"the waveform's frequency, {measured:.2f} Hz (va's zero crossings, {what}), is the .cfg's "
                        f"lf, not the relays' {relays_f_hz:g} Hz: are these the record's settings?")
    return fault_at, warnings


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.path.exists():
        print(f"replay: {args.path}: no such file or directory", file=sys.stderr)
        return 1
    comtrade = args.path.suffix.lower() == ".cfg"
    capture = args.path.suffix.lower() in (".pcapng", ".pcap")  # an IEC 61850-9-2 SV capture
    if comtrade and not args.channel_map:
        print("replay: a COMTRADE record needs --channel-map va=...,vb=...,vc=...,ia=...,ib=...,ic=...", file=sys.stderr)
        return 2
    if not (comtrade or capture) and (args.fault_at is not None or args.expect is not None):
        print("replay: --fault-at and --expect are for a COMTRADE record or an SV capture (a bag carries its own "
              "truth)", file=sys.stderr)
        return 2
    from iq_common.runtime import check_ranges
    from iq_relay.nodes.replay import _PARAMETERS

    fault_at: float | None = None
    try:
        # The relays first: the relay rate follows their nominal frequency.
        relays: tuple[Relay, ...] = load_relays(args.relays, args.sample_rate)
        f_hz = relays_frequency(relays)
        sample_rate = nominal_fs_hz(f_hz) if args.sample_rate is None else args.sample_rate
        # Every range the replay node checks, checked before anything starts (the node refused them only
        # after start-up, with a traceback from each process).
        check_ranges(_PARAMETERS, {"rate": ("--rate", args.rate), "batch_samples": ("--batch-samples", args.batch_samples),
                                   "sample_rate_hz": ("--sample-rate", sample_rate)})
        if capture:
            fault_at = args.fault_at
        if comtrade:
            fault_at, warnings = _comtrade_truth(args, f_hz)
            for warning in warnings:
                print(f"replay: warning: {warning}", file=sys.stderr)
        out_dir = prepare_out_dir(args.out, args.path.stem or "recording", prefix="replay_")
    except (SettingsFileError, ValueError) as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    replay = NodeSpec("replay", "iq_relay.nodes.replay", params=dict(
        path=str(args.path.resolve()), pacing=args.pacing, rate=args.rate, lockstep_consumers=consumers(args, relays),
        channel_map=args.channel_map, sample_rate_hz=sample_rate, batch_samples=args.batch_samples,
        fault_at_s=-1.0 if fault_at is None else fault_at, expect=args.expect or ""),
        ends_run=True)
    return run_in_own_domain("replay", out_dir,
                             lambda: [replay, *consumer_nodes(args, out_dir.resolve(), relays, source="replay")],
                             args.single_process)


if __name__ == "__main__":
    sys.exit(interruptible("replay", main))
