"""replay node: a recorded run's sampled values and ground truth, published again for the relays.

Sources: an MCAP bag (a bag directory or an .mcap file; the recorded CDR bytes
are published unchanged, so the relays see exactly what they saw live, on the
same time base) or a COMTRADE record (.cfg; resampled to the relay rate and
mapped to va..ic by `channel_map`, see iq_relay.comtrade).

Pacing (iq_common.pacing.StreamPacer): `realtime` at the original pace × `rate`,
or `max`, as fast as the consumers named in `lockstep_consumers` keep up.
Recorded trips and relay states are not replayed: the relays decide again.
The case's end is announced only once every consumer has the whole stream.
A damaged bag is replayed up to the damage, and the damage is reported.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from iq_common.jsonline import emit
from iq_common import sv_cdr, topics
from iq_common.pacing import StreamPacer, lateness_stats
from iq_common.runs import RunFilter
from iq_common.params import ParamSpec, declare
from iq_common.runtime import run_nodes
from iq_common.simclock import ClockPublisher, wall_timer
from iq_common.timebase import sample_offset_ns, split_ns
from iq_msgs.msg import FaultEvent, SampledValues, StreamProgress
from iq_relay.bag import BagError, BagTopic, header_stamp_ns, load_bag, load_schema
from iq_relay.stream import SampleBatch, batch_to_cdr

__all__ = ["ReplayNode", "ReplayItem", "bag_items", "main", "EXIT_DAMAGED"]

EXIT_DAMAGED = 3  # replayed what could be read of a damaged recording


@dataclass(frozen=True)
class ReplayItem:
    topic: str
    data: bytes  # CDR
    first_sample: int | None = None  # sampled values only; None also for a message that does not parse
    n_samples: int = 0
    sample_rate_hz: float = 0.0


def bag_items(path: Path, damage: list[str], batch_samples: int = 0) -> Iterator[ReplayItem]:
    """The sampled values and fault events of a bag, in the order of their stamps; damage notes go to `damage`.

    batch_samples > 0 joins consecutive batches into messages of that many samples (the relay
    cores decide the same however the stream is cut), which makes a fast replay cheaper per
    sample; 0 publishes the recorded messages byte for byte.
    """
    pending: list[tuple[sv_cdr.SvFrame, bytes]] = []
    pending_samples = 0

    def flush() -> Iterator[ReplayItem]:
        nonlocal pending, pending_samples
        if pending:
            yield _joined(pending)
        pending, pending_samples = [], 0

    report = load_bag(path, (topics.SAMPLED_VALUES, topics.FAULT_EVENTS))
    _check_definitions(report.topics.values())
    damage += [str(problem) for problem in report.problems]
    # In stream order: by the recorded stamps (publish times), not by when the recorder received them.
    records = sorted(report.records, key=lambda r: r.publish_time_ns)
    # Every batch's fields at once (the arrays stay in the bytes until joined); None: does not parse.
    frames = iter(sv_cdr.decode_many([r.data for r in records if r.topic == topics.SAMPLED_VALUES]))
    for record in records:
        if record.topic == topics.SAMPLED_VALUES:
            frame = next(frames)
            if batch_samples <= 0 or frame is None or frame.n_samples == 0:
                # As recorded: byte for byte, and what cannot be joined (unreadable, unequal arrays)
                # goes out as it is, for the relays to refuse.
                yield from flush()
                yield (ReplayItem(record.topic, record.data) if frame is None else
                       ReplayItem(record.topic, record.data, frame.first_sample, frame.n_samples, frame.sample_rate_hz))
                continue
            if pending and not _continues(pending[-1][0], frame):
                yield from flush()
            pending.append((frame, record.data))
            pending_samples += frame.n_samples
            if pending_samples >= batch_samples:
                yield from flush()
        elif record.topic == topics.FAULT_EVENTS:
            yield from flush()
            yield ReplayItem(record.topic, record.data)
    yield from flush()


def _stamp_ns(item: ReplayItem) -> int:
    """The recorded header stamp of a sampled-values item (its first sample's time)."""
    return header_stamp_ns(item.data) or 0


def _check_definitions(recorded: Iterable[BagTopic]) -> None:
    """Refuse a bag whose lab messages were recorded with another definition than this build's (its type
    hash differs): their bytes do not read as this version's messages (e.g. bags from before run_id)."""
    for t in recorded:
        if not t.type_name.startswith("iq_msgs/") or not t.type_hash:
            continue
        ours = load_schema(t.type_name).type_hash
        if ours and t.type_hash != ours:
            raise BagError(f"{t.name} was recorded with another definition of {t.type_name} ({t.type_hash}); this "
                           f"build's is {ours}: its messages cannot be read as this version's")


def _continues(last: sv_cdr.SvFrame, frame: sv_cdr.SvFrame) -> bool:
    """Only a seamless continuation may be joined: a gap, a change of stream or quality stays visible."""
    return (frame.first_sample == last.first_sample + last.n_samples and frame.sv_id == last.sv_id
            and frame.conf_rev == last.conf_rev and frame.sample_rate_hz == last.sample_rate_hz
            and frame.quality == last.quality and frame.smp_synch == last.smp_synch)


def _joined(pending: list[tuple[sv_cdr.SvFrame, bytes]]) -> ReplayItem:
    f = pending[0][0]
    samples = sv_cdr.join_samples([d for _, d in pending], [x for x, _ in pending])
    data = sv_cdr.encode(stamp_sec=f.stamp_sec, stamp_nanosec=f.stamp_nanosec, frame_id=f.frame_id, sv_id=f.sv_id,
                         conf_rev=f.conf_rev, first_sample=f.first_sample, sample_rate_hz=f.sample_rate_hz,
                         smp_synch=f.smp_synch, quality=f.quality, v=samples[:, :3], i=samples[:, 3:],
                         run_id=f.run_id)
    return ReplayItem(topics.SAMPLED_VALUES, data, f.first_sample, samples.shape[0], f.sample_rate_hz)


def _as_run(item: ReplayItem, run_id: str) -> ReplayItem:
    """The item as a message of this replay's run: the samples and every other field as recorded, the
    run_id replaced (a replay is a run of its own; the recorded run's id stays in the bag). A message
    that does not parse goes out as it is, for the relays to refuse; one with arrays of unequal lengths
    too (the relays then see the gap it leaves in the sample counter and block)."""
    if item.topic == topics.FAULT_EVENTS:
        try:
            event = deserialize_message(item.data, FaultEvent)
        except Exception:  # rclpy raises bare exceptions for bytes that are not the type
            return item
        event.run_id = run_id
        return ReplayItem(item.topic, bytes(serialize_message(event)))
    if item.first_sample is None or item.n_samples == 0:
        return item
    f = sv_cdr.decode(item.data)
    data = sv_cdr.encode(stamp_sec=f.stamp_sec, stamp_nanosec=f.stamp_nanosec, frame_id=f.frame_id, sv_id=f.sv_id,
                         conf_rev=f.conf_rev, first_sample=f.first_sample, sample_rate_hz=f.sample_rate_hz,
                         smp_synch=f.smp_synch, quality=f.quality, v=f.samples[:, :3], i=f.samples[:, 3:],
                         run_id=run_id)
    return ReplayItem(item.topic, data, item.first_sample, item.n_samples, item.sample_rate_hz)


# The ground truth of a foreign record (scripts/replay --expect): (fault type, m_f) as the logger judges them
# (iq_relay.comparison.judge). A record says nothing about the fault's place, so m_f stands for the expectation:
# 0 lies inside every zone (the relays must trip), 1.5 beyond every reach a zone can be set to (reach < 1.5:
# they must restrain); "none": no fault (any trip is spurious); "" (no truth): "unknown", not judged.
EXPECTATIONS = {"internal": ("fault", 0.0), "external": ("fault", 1.5), "none": ("none", 0.0), "": ("unknown", 0.0)}


def _case_items(case: dict[str, Any], batches: Iterable[SampleBatch], inception: int | None,
                sv_id: str | None = None) -> Iterator[ReplayItem]:
    """A foreign record's one case as a stream: its start, its batches (published under sv_id if given) with
    the inception event just before the batch that holds the inception sample (as the simulator sends it;
    None: none known), and its end."""
    yield ReplayItem(topics.FAULT_EVENTS, bytes(serialize_message(FaultEvent(event=FaultEvent.EVENT_CASE_START,
                                                                             **case))))
    end = 0
    for batch in batches:
        if inception is not None and inception < batch.end_sample:
            event = FaultEvent(event=FaultEvent.EVENT_FAULT_INCEPTION, inception_sample=inception, sample=inception,
                               **case)
            stamp_ns = batch.stamp_ns + sample_offset_ns(inception - batch.first_sample, batch.sample_rate_hz)
            for header in (event.header.stamp, event.inception_stamp):
                header.sec, header.nanosec = split_ns(stamp_ns)
            yield ReplayItem(topics.FAULT_EVENTS, bytes(serialize_message(event)))
            inception = None
        end = batch.end_sample
        yield ReplayItem(topics.SAMPLED_VALUES, batch_to_cdr(batch, sv_id=sv_id), batch.first_sample, batch.n,
                         batch.sample_rate_hz)
    yield ReplayItem(topics.FAULT_EVENTS, bytes(serialize_message(FaultEvent(event=FaultEvent.EVENT_CASE_END,
                                                                             sample=end, **case))))


def comtrade_items(path: Path, channel_map: str, sample_rate_hz: float, batch_size: int,
                   damage: list[str], fault_at_s: float | None = None, expect: str = "") -> Iterator[ReplayItem]:
    """A COMTRADE record as a stream: one case; its fault inception at fault_at_s (s from the record's start,
    None: none known) and the expectation `expect` (EXPECTATIONS; "": no truth, fault type "unknown")."""
    from iq_relay.comtrade import comtrade_batches, parse_channel_map

    fault_type, m_f = EXPECTATIONS[expect]
    inception = None if fault_at_s is None or fault_type == "none" else round(fault_at_s * sample_rate_hz)
    case = dict(case_id=path.stem, source_kind="COMTRADE", fault_type=fault_type, m_f=m_f, sample_rate_hz=sample_rate_hz)
    batches = comtrade_batches(path, parse_channel_map(channel_map), sample_rate_hz, batch_size,
                               on_damage=lambda exc: damage.append(str(exc)))
    yield from _case_items(case, batches, inception, sv_id=path.stem)


CAPTURES = (".pcapng", ".pcap")
_SV_RATES = (4000.0, 4800.0)  # 9-2LE at 50 / 60 Hz, IEC 61869-9


def capture_items(path: Path, batch_size: int, damage: list[str], fault_at_s: float | None = None,
                  expect: str = "", sv_id: str = "") -> Iterator[ReplayItem]:
    """An IEC 61850-9-2 capture (pcapng or pcap) as a stream: the SV stream `sv_id` (empty: the first heard) put
    together as the IED's process-bus input does it (iq_relay.process_bus.SvAssembler), on the capture's
    clock: the first frame's sample is its smpCnt, its time the capture's. One case; its inception at
    fault_at_s (s after the first frame), its truth `expect` as for COMTRADE."""
    from iq_common.iec61850 import sv
    from iq_common.iec61850.link import ETHERTYPE_SV, ethertype_of
    from iq_common.iec61850.pcap import read_frames
    from iq_relay.process_bus import SvAssembler

    frames = []
    for captured in read_frames(path, on_warning=lambda w: damage.append(str(w))):
        if len(captured.frame) < 14 or ethertype_of(captured.frame) != ETHERTYPE_SV or captured.t_ns is None:
            continue
        try:
            frame = sv.decode_sv(captured.frame)
        except sv.SvDecodeError as exc:
            damage.append(f"frame at {captured.t_ns} ns: {exc}")
            continue
        sv_id = sv_id or (frame.asdus[0].sv_id if frame.asdus else "")
        if frame.asdus and frame.asdus[0].sv_id == sv_id:
            frames.append((captured.t_ns, frame))
    if not frames:
        raise ValueError(f"{path}: no Sampled Values frames" + (f" of svID {sv_id!r}" if sv_id else ""))
    n_asdus = sum(len(f.asdus) for _, f in frames)
    span_s = (frames[-1][0] - frames[0][0]) / 1e9
    measured = (n_asdus - len(frames[-1][1].asdus)) / span_s if span_s > 0 else _SV_RATES[0]
    rate = min(_SV_RATES, key=lambda r: abs(r - measured))  # the frames carry no rate in 9-2LE: from their pace
    t_first, first = frames[0][0], frames[0][1].asdus[0].smp_cnt
    assembler = SvAssembler(rate, batch_size, epoch_ns=t_first - round(first * 1e9 / rate))  # counter 0 = smpCnt 0

    def batches() -> Iterator[SampleBatch]:
        for t_ns, frame in frames:
            yield from assembler.feed_frame(frame, t_ns)
        yield from assembler.flush()
        damage.extend(assembler.stats.notes)

    fault_type, m_f = EXPECTATIONS[expect]
    inception = None if fault_at_s is None or fault_type == "none" else first + round(fault_at_s * rate)
    case = dict(case_id=path.stem, source_kind="PCAP", fault_type=fault_type, m_f=m_f, sample_rate_hz=rate)
    yield from _case_items(case, batches(), inception)


_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("path", "", "bag directory, .mcap file, COMTRADE .cfg or SV capture (.pcapng, .pcap) to replay"),
    ParamSpec("pacing", "max", "realtime (original pace × rate) or max (as fast as the consumers keep up)"),
    ParamSpec("rate", 1.0, "realtime pacing: × real time", (0.001, 1000.0)),
    ParamSpec("lockstep_consumers", [""], "node names whose StreamProgress gates the stream"),
    ParamSpec("window_batches", 20, "max pacing: batches in flight beyond the slowest consumer", (1, 1000)),
    ParamSpec("start_timeout_s", 120.0, "how long to wait for the consumers (s); as the simulator's", (0.0, 3600.0)),
    ParamSpec("channel_map", "", "COMTRADE: va=NAME,vb=...,ic=NAME[,v_scale=..,i_scale=..]"),
    ParamSpec("sample_rate_hz", 5000.0, "COMTRADE: the relay rate to resample to (Hz)", (1000.0, 100000.0)),
    ParamSpec("batch_size", 5, "COMTRADE: samples per message", (1, 10000)),
    ParamSpec("run_id", "", "this replay's run identity, written into every message it publishes (the recorded run's "
                            "is replaced); other runs' progress is ignored (empty: keep the recorded ids, take any "
                            "progress)"),
    ParamSpec("batch_samples", 0, "bag: join recorded batches into messages of this many samples (0: as recorded)",
                                  (0, 100000)),
    ParamSpec("fault_at_s", -1.0, "COMTRADE, capture: fault inception, s from the record's start (< 0: none known)",
                                  (-1.0, 1e6)),
    ParamSpec("expect", "", "COMTRADE, capture: internal, external or none (empty: no ground truth, not judged)"),
)


class ReplayNode(Node):
    def __init__(self, node_name: str = "replay", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        p = declare(self, _PARAMETERS)
        path = Path(p["path"])
        if not path.exists():
            raise FileNotFoundError(f"nothing to replay at {path}")
        self.damage: list[str] = []
        # The whole recording is read (and re-batched) now, while the consumers start, so that the
        # stream goes out at the pace of its consumers, not of the reader (the bag reader holds the
        # whole file in memory anyway). load_s in the final report says what that took.
        loading = time.monotonic()
        if path.suffix.lower() in CAPTURES:
            if p["expect"] not in EXPECTATIONS:
                raise ValueError(f"expect must be one of internal, external, none or empty, got {p['expect']!r}")
            items = list(capture_items(path, int(p["batch_size"]), self.damage,
                                       None if p["fault_at_s"] < 0 else float(p["fault_at_s"]), p["expect"]))
        elif path.suffix.lower() == ".cfg":
            if not p["channel_map"]:
                raise ValueError("a COMTRADE replay needs channel_map (va=...,vb=...,vc=...,ia=...,ib=...,ic=...)")
            if p["expect"] not in EXPECTATIONS:
                raise ValueError(f"expect must be one of internal, external, none or empty, got {p['expect']!r}")
            items = list(comtrade_items(path, p["channel_map"], float(p["sample_rate_hz"]), int(p["batch_size"]),
                                        self.damage, None if p["fault_at_s"] < 0 else float(p["fault_at_s"]),
                                        p["expect"]))
        else:
            items = list(bag_items(path, self.damage, int(p["batch_samples"])))
        self.run = RunFilter(str(p["run_id"]), self.get_logger().warning)
        if self.run.run_id:
            items = [_as_run(item, self.run.run_id) for item in items]
        self.load_s = time.monotonic() - loading
        self._items = iter(items)
        self._p = p
        self._pending: ReplayItem | None = None
        self._held_end: bytes | None = None  # the case end, announced once the consumers are through
        self._end_sample = 0
        self._exhausted = False
        self._finished_at: float | None = None
        self.batches_sent = 0
        self.departures: list[tuple[int, int]] = []
        self.pacer: StreamPacer | None = None
        self._sv_pub = self.create_publisher(SampledValues, topics.SAMPLED_VALUES, topics.SAMPLED_VALUES_QOS)
        self._event_pub = self.create_publisher(FaultEvent, topics.FAULT_EVENTS, topics.EVENTS_QOS)
        self.create_subscription(StreamProgress, topics.STREAM_PROGRESS, self._on_progress, topics.EVENTS_QOS)
        self._progress_seen: list[tuple[str, int]] = []
        self._stream_ns = 0  # the stream's time after the last batch sent (0: none yet)
        self.clock_pub = ClockPublisher(self)  # the graph's clock, from the recorded stamps (iq_common.simclock)
        wall_timer(self, 0.001 if p["pacing"] == "max" else 0.0005, self._tick)  # pacing: wall time
        self.get_logger().info(f"replaying {path} ({p['pacing']}"
                               + (f" × {p['rate']:g})" if p["pacing"] == "realtime" else ")"))

    def _next(self) -> ReplayItem | None:
        if self._pending is None and not self._exhausted:
            self._pending = next(self._items, None)
            self._exhausted = self._pending is None
        return self._pending

    def _make_pacer(self, fs: float, batch_samples: int) -> StreamPacer:
        p = self._p
        pacer = StreamPacer(p["pacing"], fs, frozenset(p["lockstep_consumers"]), rate=float(p["rate"]),
                            window_samples=int(p["window_batches"]) * batch_samples,
                            start_timeout_s=float(p["start_timeout_s"]))
        for consumer, sample in self._progress_seen:
            pacer.on_progress(consumer, sample)
        return pacer

    def _tick(self) -> None:
        if self._finished_at is not None:
            return
        while (item := self._next()) is not None:
            if item.topic == topics.FAULT_EVENTS:  # in order with the stream
                if deserialize_message(item.data, FaultEvent).event == FaultEvent.EVENT_CASE_END:
                    self._held_end = item.data
                else:
                    self._event_pub.publish(item.data)
                self._pending = None
                continue
            if self.pacer is None:
                if item.first_sample is None:
                    self.damage.append(f"an unreadable SampledValues ({len(item.data)} bytes) before the stream: "
                                       "not replayed")
                    self._pending = None
                    continue
                self.pacer = self._make_pacer(item.sample_rate_hz, item.n_samples)
            # A message that does not parse goes out as recorded, in its place, for the relays to refuse.
            first = self._end_sample if item.first_sample is None else item.first_sample
            if self.pacer.started_ns is None:
                if self.clock_pub.now_ns is None and item.first_sample is not None:
                    self.clock_pub.advance(_stamp_ns(item))  # the first sample's time, until the start
                if not self.pacer.ready(self._sv_pub.get_subscription_count()):
                    self.clock_pub.repeat()
                    return
                self.pacer.start(origin_sample=first)
            if not self.pacer.may_send(first):
                return
            self._sv_pub.publish(item.data)
            self.pacer.sent(first, item.n_samples)
            self.departures.append((first, time.monotonic_ns()))
            self.batches_sent += 1
            self._end_sample = first + item.n_samples
            self._pending = None
            if item.first_sample is not None and _stamp_ns(item):  # the time of the next sample: this batch's end
                self._stream_ns = _stamp_ns(item) + sample_offset_ns(item.n_samples, item.sample_rate_hz)
                self.clock_pub.advance(self._stream_ns)
        if self.pacer is None or self.pacer.consumers_have(self._end_sample):
            self.clock_pub.advance(self._stream_ns, final=True)
            if self._held_end is not None:
                self._event_pub.publish(self._held_end)
            # Always the end of the data: a case the recording did not end (an interrupted run) is closed
            # by the logger as incomplete, and the replay ends.
            self._event_pub.publish(FaultEvent(event=FaultEvent.EVENT_DATA_END, run_id=self.run.run_id,
                                               sample=self._end_sample))
            self._finished_at = time.monotonic()
            for note in self.damage:
                self.get_logger().error(f"replayed up to the damage: {note}")

    def _on_progress(self, msg: StreamProgress) -> None:
        if not self.run.admits(msg.run_id, "stream progress"):
            return
        self._progress_seen.append((msg.consumer, int(msg.next_sample)))
        if self.pacer is not None:
            self.pacer.on_progress(msg.consumer, msg.next_sample)
            if self.pacer.pacing == "max" and self.pacer.started_ns is not None:
                self._tick()

    def is_done(self) -> bool:
        return self._finished_at is not None and time.monotonic() - self._finished_at > 0.5

    @property
    def exit_code(self) -> int:
        return EXIT_DAMAGED if self.damage else 0

    def finish(self) -> None:
        self.get_logger().info(f"replayed {self.batches_sent} batches")
        report: dict[str, Any] = {"node": self.get_name(), "replayed_batches": self.batches_sent, "damage": self.damage,
                                  "load_s": round(self.load_s, 3)}
        if self.pacer is not None and self.pacer.started_ns is not None and self._finished_at is not None:
            # Speed of the stream itself, from the first batch out to the last consumer through it.
            stream_s = (self._end_sample - self.pacer.origin_sample) / self.pacer.sample_rate_hz
            wall_s = self._finished_at - self.pacer.started_ns / 1e9
            report.update(stream_s=stream_s, wall_s=round(wall_s, 3), x_realtime=round(stream_s / wall_s, 1))
        emit(report)
        if self.pacer is not None and self.pacer.pacing == "realtime":
            emit({"node": self.get_name(), "departures": lateness_stats(self.departures, self.pacer)})


def main(argv: Sequence[str] | None = None) -> int:
    return run_nodes(lambda: [ReplayNode()], argv)


if __name__ == "__main__":
    sys.exit(main())
