"""Relay nodes: the TD21 and quadrilateral elements behind a sampled-value subscription.

Wiring only. Each batch goes through `iq_relay.stream.batch_from_msg` (structure)
and `iq_relay.guard.StreamGuard` (continuity, values, quality) before the
element sees it; the element's trip events become `Trip` messages on
`/relays/trips` (or `/relays/test_trips` when decided on test-flagged data);
`RelayState` carries the per-loop quantities of every batch; `/diagnostics`
says why an element is blocked. In "max" pacing the node reports its progress
so that the simulator never outruns it.

    python -m iq_relay.nodes.relay td21 --ros-args -r __node:=td21_k11 -p relay_id:=td21_k11 -p k_restraint:=1.1
    python -m iq_relay.nodes.relay quad
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from grid_sim import topics
from grid_sim.runtime import run_nodes
from grid_sim.system import DEFAULT_SYSTEM
from grid_sim.timebase import sample_offset_ns, split_ns
from iq_msgs.msg import RelayState, SampledValues, StreamProgress, Trip
from iq_relay.core import LOOPS, QuadElement, QuadSettings, TD21Element, TD21Settings, TripEvent, ZoneSettings
from iq_relay.guard import StreamGuard, Verdict
from iq_relay.nodes._params import ParamSpec, ValidatedParameters
from iq_relay.stream import SampleBatch, StreamError, batch_from_msg

__all__ = ["RelayNode", "TD21RelayNode", "QuadRelayNode", "main", "KINDS"]

NOMINAL_FS_HZ = 5000.0  # SPEC §1; the settings are rebuilt for the rate the stream actually has

_LINE_SPECS = (
    ParamSpec("r1_ohm", 0.0, "line positive-sequence resistance, line total (Ω)", (1e-4, 1e4)),
    ParamSpec("l1_h", 0.0, "line positive-sequence inductance, line total (H)", (1e-7, 10.0)),
    ParamSpec("r0_ohm", 0.0, "line zero-sequence resistance, line total (Ω)", (1e-4, 1e4)),
    ParamSpec("l0_h", 0.0, "line zero-sequence inductance, line total (H)", (1e-7, 10.0)),
    ParamSpec("f_hz", 0.0, "system frequency (Hz)", (1.0, 1000.0)),
    ParamSpec("cutoff_hz", 0.0, "3rd-order Butterworth anti-aliasing low-pass cut-off (Hz)", (1.0, 1e5)),
)

_TD21_SPECS = _LINE_SPECS + (
    ParamSpec("reach", 0.0, "zone-1 reach m, per unit of line length, in (0, 1.5)", (0.0, 1.5)),
    ParamSpec("k_restraint", 0.0, "restraint factor K >= 1", (1.0, 100.0)),
    ParamSpec("p_cycles", 0, "incremental-quantity memory p, cycles >= 1", (1, 50)),
    ParamSpec("t_trip_s", 0.0, "time criterion: running sum above zero for this long (s)", (0.0, 1.0)),
    ParamSpec("e_threshold_vs", 0.0, "threshold criterion E_th (V·s)", (0.0, 1e9)),
    ParamSpec("criterion", "", "published criterion: 'time' or 'threshold'"),
    ParamSpec("dv_pickup_v", 0.0, "disturbance detector, incremental voltage pickup (V)", (0.0, 1e7)),
    ParamSpec("di_pickup_a", 0.0, "disturbance detector, incremental current pickup (A)", (0.0, 1e6)),
    ParamSpec("freeze_memory", False, "freeze the memory on disturbance detection"),
    ParamSpec("hold_time_s", 0.0, "how long the frozen memory is used (s)", (0.0, 10.0)),
    ParamSpec("guard_s", 0.0, "frozen cycles end this long before detection (s)", (0.0, 1.0)),
)

_ZONE_FIELDS = ("reach", "tilt_deg", "r_lg_ohm", "r_ll_ohm", "r_left_ohm", "delay_s", "dir_min_deg", "dir_max_deg")
_ZONE_BOUNDS = {"reach": (0.0, 1.5), "tilt_deg": (-45.0, 45.0), "r_lg_ohm": (0.0, 1e4), "r_ll_ohm": (0.0, 1e4),
                "r_left_ohm": (0.0, 1e4), "delay_s": (0.0, 10.0), "dir_min_deg": (-90.0, 180.0),
                "dir_max_deg": (-90.0, 180.0)}
_QUAD_SPECS = _LINE_SPECS + (
    ParamSpec("i_min_a", 0.0, "loop current supervision, A RMS", (0.0, 1e5)),
    ParamSpec("mimic", False, "mimic (DC-offset) filter on the currents"),
) + tuple(ParamSpec(f"{zone}.{name}", 0.0, f"{zone}: {name}", _ZONE_BOUNDS[name])
          for zone in ("zone1", "zone2") for name in _ZONE_FIELDS)

_COMMON_SPECS = (
    ParamSpec("relay_id", "", "this relay instance's id in trips and comparisons (default: the node name)"),
    ParamSpec("stall_timeout_s", 0.1, "block when no batch arrives for this long (s); 0 disables", (0.0, 60.0)),
    ParamSpec("report_progress", True, "publish StreamProgress (the simulator's lockstep in max pacing)"),
)


def _with_defaults(specs: Sequence[ParamSpec], defaults: Mapping[str, Any]) -> list[ParamSpec]:
    return [dataclasses.replace(s, default=defaults[s.name]) for s in specs]


class RelayNode(Node):
    """Common wiring of a relay element; subclasses say which element and which settings."""

    kind = ""
    specs: Sequence[ParamSpec] = ()
    elements: Sequence[str] = ()
    criterion = ""

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._fs = NOMINAL_FS_HZ
        # The core's own defaults (from the SPEC line), so no default is written twice.
        defaults = self.settings_defaults()
        self._common = ValidatedParameters(self, _with_defaults(_COMMON_SPECS, {
            "relay_id": node_name, "stall_timeout_s": 0.1, "report_progress": True}), dict, self._on_common)
        self._params = ValidatedParameters(self, _with_defaults(self.specs, defaults), self._build,
                                           self._on_settings)
        self.relay_id: str = self._common.values["relay_id"] or node_name
        self._element = self.make_element(self._params.settings)
        self._guard = self._make_guard()
        self._origin: int | None = None  # stream sample of the element's sample 0
        self._epoch_ns: int | None = None
        self._sv_id = ""
        self._next_sample = 0
        self._diag_reason: str | None = None
        self._blocked = True
        self.trips_published = 0
        self._trip_pub = self.create_publisher(Trip, topics.TRIPS, topics.EVENTS_QOS)
        self._test_trip_pub = self.create_publisher(Trip, topics.TEST_TRIPS, topics.EVENTS_QOS)
        self._state_pub = self.create_publisher(RelayState, topics.RELAY_STATE, topics.STATE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._progress_pub = self.create_publisher(StreamProgress, topics.STREAM_PROGRESS, topics.EVENTS_QOS)
        self.create_subscription(SampledValues, topics.SAMPLED_VALUES, self._on_batch, topics.SAMPLED_VALUES_QOS)
        self.create_timer(0.02, self._check_stall)
        self.create_timer(1.0, self._publish_diagnostics)
        if self._common.values["report_progress"]:
            # "ready": announced before any data, so the simulator can wait for every relay.
            self._publish_progress()

    # --- what a subclass provides ------------------------------------------------------------
    def settings_defaults(self) -> dict[str, Any]:
        raise NotImplementedError

    def build_settings(self, values: Mapping[str, Any], fs_hz: float) -> Any:
        raise NotImplementedError

    def make_element(self, settings: Any) -> Any:
        raise NotImplementedError

    def arm_samples(self, settings: Any) -> int:
        """Good samples the element needs after a restart before it can decide."""
        return int(settings.arm_samples)

    def decisions(self, out: Any) -> Sequence[TripEvent]:
        return out.events

    def fill_state(self, msg: RelayState, out: Any) -> None:
        raise NotImplementedError

    # --- settings -----------------------------------------------------------------------------
    def _build(self, values: Mapping[str, Any]) -> Any:
        return self.build_settings(values, self._fs)

    def _make_guard(self) -> StreamGuard:
        return StreamGuard(rearm_samples=self.arm_samples(self._params.settings),
                           stall_timeout_s=float(self._common.values["stall_timeout_s"]))

    def _on_settings(self, settings: Any) -> None:
        # New settings: a new element, which re-arms on the data that follows.
        self._element = self.make_element(settings)
        self._guard = self._make_guard()
        self._origin = None
        self.get_logger().info("settings changed; element restarted")

    def _on_common(self, _values: Any) -> None:
        self.relay_id = self._common.values["relay_id"] or self.get_name()
        self._guard = self._make_guard()
        self._origin = None

    # --- the stream -----------------------------------------------------------------------------
    def _on_batch(self, msg: SampledValues) -> None:
        arrival_s = time.monotonic()
        try:
            batch = batch_from_msg(msg)
        except StreamError as exc:
            self._guard.reject(str(exc))
            self._restart_element()
            self._set_blocked(True, str(exc))
            return
        if batch.sample_rate_hz != self._fs and not self._adopt_rate(batch):
            return
        self._epoch_ns = batch.stamp_ns - sample_offset_ns(batch.first_sample, batch.sample_rate_hz)
        self._sv_id = batch.sv_id
        decision = self._guard.judge(batch, arrival_s)
        if decision.verdict is not Verdict.PROCESS:
            self._restart_element()
        self._set_blocked(decision.blocked, decision.reason)
        if decision.verdict is not Verdict.RESET_AND_DROP:
            self._process(batch, decision.test, decision.blocked)
        self._next_sample = max(self._next_sample, batch.end_sample)
        if self._common.values["report_progress"]:
            self._publish_progress()

    def _adopt_rate(self, batch: SampleBatch) -> bool:
        """The element is set for the stream's rate; a rate it cannot use blocks it."""
        try:
            settings = self.build_settings(self._params.values, batch.sample_rate_hz)
        except ValueError as exc:
            self._restart_element()
            self._set_blocked(True, f"sampling rate {batch.sample_rate_hz} Hz not usable: {exc}")
            return False
        self._fs = batch.sample_rate_hz
        self._params.settings = settings
        self._element = self.make_element(settings)
        self._guard = self._make_guard()
        self._origin = None
        return True

    def _restart_element(self) -> None:
        self._element.reset()
        self._origin = None

    def _process(self, batch: SampleBatch, test: bool, blocked: bool) -> None:
        if self._origin is None:
            self._origin = batch.first_sample
        out = self._element.process(batch.v, batch.i)
        for event in self.decisions(out):
            sample = self._origin + event.sample
            if blocked:
                # The element re-arms on its own memory; the guard's block is a second lock.
                self.get_logger().error(f"{event.element} decision at sample {sample} suppressed: element blocked")
                continue
            self._publish_trip(event, sample, test)
        state = RelayState(relay_id=self.relay_id, element_kind=self.kind, sample=batch.end_sample - 1,
                           elements=list(self.elements), criterion=self.criterion, loops=list(LOOPS),
                           blocked=blocked, blocked_reason=self._guard.blocked_reason if blocked else "")
        self._stamp(state.header, batch.end_sample - 1)
        self.fill_state(state, out)
        self._state_pub.publish(state)

    def _publish_trip(self, event: TripEvent, sample: int, test: bool) -> None:
        msg = Trip(relay_id=self.relay_id, element=event.element, criterion=event.criterion or "",
                   loops=list(event.loops), sample=sample, operate=event.operate, test=test)
        self._stamp(msg.header, sample)
        (self._test_trip_pub if test else self._trip_pub).publish(msg)
        self.trips_published += 1
        verb = "trip" if event.operate else "reset"
        self.get_logger().info(f"{event.element} {verb} {','.join(event.loops)} at sample {sample}"
                               + (" (test)" if test else ""))

    def _stamp(self, header: Any, sample: int) -> None:
        header.frame_id = "bus1"
        if self._epoch_ns is not None:
            header.stamp.sec, header.stamp.nanosec = split_ns(self._epoch_ns + sample_offset_ns(sample, self._fs))

    def _publish_progress(self) -> None:
        msg = StreamProgress(consumer=self.get_name(), sv_id=self._sv_id, next_sample=self._next_sample)
        self._stamp(msg.header, max(self._next_sample - 1, 0))
        self._progress_pub.publish(msg)

    # --- supervision ------------------------------------------------------------------------------
    def _check_stall(self) -> None:
        reason = self._guard.check_stall(time.monotonic())
        if reason is not None:
            self._restart_element()
            self._set_blocked(True, reason)

    def _set_blocked(self, blocked: bool, reason: str) -> None:
        changed = blocked != self._blocked or (blocked and reason != self._diag_reason)
        self._blocked, self._diag_reason = blocked, reason if blocked else ""
        if changed:
            if blocked:
                self.get_logger().warning(f"element blocked: {reason}")
            else:
                self.get_logger().info("element armed")
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        level = DiagnosticStatus.OK
        message = "armed"
        if self._blocked:
            filling = self._diag_reason in ("filling the element's memory", "no data yet", "")
            level = DiagnosticStatus.OK if filling else DiagnosticStatus.ERROR
            message = f"blocked: {self._diag_reason or 'no data yet'}"
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: {self.kind} element", message=message,
                                  hardware_id=self._sv_id,
                                  values=[KeyValue(key="relay_id", value=self.relay_id),
                                          KeyValue(key="next_sample", value=str(self._next_sample)),
                                          KeyValue(key="sample_rate_hz", value=str(self._fs))])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)


class TD21RelayNode(RelayNode):
    kind = "td21"
    specs = _TD21_SPECS
    elements = ("td21.zone1",)

    @property
    def criterion(self) -> str:
        return str(self._params.settings.criterion)

    def __init__(self, node_name: str = "td21_relay", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)

    def settings_defaults(self) -> dict[str, Any]:
        s = TD21Settings.from_line(DEFAULT_SYSTEM.line, fs_hz=NOMINAL_FS_HZ, f_hz=DEFAULT_SYSTEM.f_hz)
        return {spec.name: getattr(s, spec.name) for spec in _TD21_SPECS}

    def build_settings(self, values: Mapping[str, Any], fs_hz: float) -> TD21Settings:
        return TD21Settings(fs_hz=fs_hz, **{s.name: values[s.name] for s in _TD21_SPECS})

    def make_element(self, settings: TD21Settings) -> TD21Element:
        return TD21Element(settings)

    def arm_samples(self, settings: TD21Settings) -> int:
        return settings.frontend.arm_samples

    def decisions(self, out: Any) -> Sequence[TripEvent]:
        return out.trips(self._params.settings.criterion)

    def fill_state(self, msg: RelayState, out: Any) -> None:
        msg.psi_op = out.psi_op[-1].tolist()
        msg.psi_rst = out.psi_rst[-1].tolist()
        msg.running_sum = out.running_sum[-1].tolist()
        msg.window_expired = bool(out.window_expired)


class QuadRelayNode(RelayNode):
    kind = "quad"
    specs = _QUAD_SPECS
    elements = ("quad.zone1", "quad.zone2")

    def __init__(self, node_name: str = "quad_relay", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)

    def settings_defaults(self) -> dict[str, Any]:
        s = QuadSettings.from_line(DEFAULT_SYSTEM.line, fs_hz=NOMINAL_FS_HZ, f_hz=DEFAULT_SYSTEM.f_hz)
        values = {spec.name: getattr(s, spec.name) for spec in _QUAD_SPECS if "." not in spec.name}
        for zone in ("zone1", "zone2"):
            values.update({f"{zone}.{name}": float(getattr(getattr(s, zone), name)) for name in _ZONE_FIELDS})
        return values

    def build_settings(self, values: Mapping[str, Any], fs_hz: float) -> QuadSettings:
        zones = {zone: ZoneSettings(**{name: values[f"{zone}.{name}"] for name in _ZONE_FIELDS})
                 for zone in ("zone1", "zone2")}
        flat = {s.name: values[s.name] for s in _QUAD_SPECS if "." not in s.name}
        return QuadSettings(fs_hz=fs_hz, **flat, **zones)

    def make_element(self, settings: QuadSettings) -> QuadElement:
        return QuadElement(settings)

    def fill_state(self, msg: RelayState, out: Any) -> None:
        z = out.apparent_impedance[-1]
        msg.r_ohm = np.real(z).tolist()
        msg.x_ohm = np.imag(z).tolist()


KINDS: dict[str, type[RelayNode]] = {"td21": TD21RelayNode, "quad": QuadRelayNode}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in KINDS:
        print(f"usage: relay {{{'|'.join(KINDS)}}} [--ros-args ...]", file=sys.stderr)
        return 2
    kind = args.pop(0)
    return run_nodes(lambda: [KINDS[kind]()], args)


def td21_main() -> int:
    return main(["td21", *sys.argv[1:]])


def quad_main() -> int:
    return main(["quad", *sys.argv[1:]])


if __name__ == "__main__":
    sys.exit(main())
