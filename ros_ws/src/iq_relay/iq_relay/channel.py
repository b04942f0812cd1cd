"""A relay as it runs on a stream: settings, stream guard, element and the stream's sample counter.

`RelayChannel` is what a relay node does with each batch, without ROS: the
node, the replay and the offline sweeps all feed batches to it and get the
same decisions. Settings are given as flat values (the relay node's ROS
parameter names); `default_values(kind)` holds the cores' defaults for the
SPEC line, so no default is written twice.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from iq_relay.core import TripEvent
from iq_relay.guard import GuardDecision, StreamGuard, Verdict
from iq_relay.kinds import KIND_NAMES, NOMINAL_FS_HZ, RELAY_KINDS, ZONE_FIELDS, Zone, relay_kind
from iq_relay.stream import SampleBatch

__all__ = ["KINDS", "ELEMENTS", "ZONE_FIELDS", "default_values", "build_settings", "RelayChannel", "Decision",
           "ChannelOutput", "NOMINAL_FS_HZ"]

# What differs between kinds is the registry's (iq_relay.kinds); these are its views.
KINDS = KIND_NAMES
ELEMENTS = {name: kind.elements for name, kind in RELAY_KINDS.items()}


def default_values(kind: str) -> dict[str, Any]:
    """Flat settings of a relay kind: the cores' defaults for the lab's line (iq_relay.line.LAB_LINE)."""
    return relay_kind(kind).defaults()


def build_settings(kind: str, values: Mapping[str, Any], fs_hz: float) -> Any:
    """The validated settings object (SettingError, a ValueError, names a value out of range)."""
    k = relay_kind(kind)
    return k.settings({**k.defaults(), **values}, fs_hz)


@dataclass(frozen=True)
class Decision:
    event: TripEvent
    sample: int  # the deciding sample in the stream's counter
    test: bool  # decided on test-flagged data


@dataclass(frozen=True)
class ChannelOutput:
    guard: GuardDecision
    decisions: tuple[Decision, ...] = ()
    element_output: Any = None  # the element's output for this batch (None when the batch was withheld)
    suppressed: tuple[Decision, ...] = field(default=())  # decisions while blocked (never published)


class RelayChannel:
    """One relay element on one stream: feed it batches in arrival order."""

    def __init__(self, kind: str, values: Mapping[str, Any] | None = None, *, stall_timeout_s: float = 0.0,
                 fs_hz: float = NOMINAL_FS_HZ) -> None:
        self.relay_kind = relay_kind(kind)  # ValueError naming the kinds for an unknown one
        self.kind = kind
        self.values = {**default_values(kind), **(values or {})}
        self.stall_timeout_s = stall_timeout_s
        # The trips as published ((element, test): (loops operating, criterion)): what a restart must release.
        self._standing: dict[tuple[str, bool], tuple[set[str], str | None]] = {}
        self._configure(build_settings(kind, self.values, fs_hz))

    def _configure(self, settings: Any) -> None:
        self.settings = settings
        self.element = self.relay_kind.element(settings)
        self.guard = StreamGuard(rearm_samples=self.relay_kind.arm_samples(settings), stall_timeout_s=self.stall_timeout_s)
        self._origin: int | None = None  # stream sample of the element's sample 0
        # New settings make a new element: trips of the old one still standing are released too.
        self._release_pending = True  # _releases: a reset for each trip still standing, if any

    @property
    def criterion(self) -> str:
        return self.relay_kind.criterion(self.settings)

    @property
    def elements(self) -> Sequence[str]:
        return self.relay_kind.elements

    @property
    def zones(self) -> tuple[Zone, ...]:
        """Each element's reach and delay as it is set now, in the order of `elements`."""
        return self.relay_kind.zones(self.settings)

    def reconfigure(self, values: Mapping[str, Any]) -> None:
        """New settings (validated first: a bad value raises and leaves the channel as it was)."""
        merged = {**self.values, **values}
        settings = build_settings(self.kind, merged, self.settings.fs_hz)
        self.values = merged
        self._configure(settings)

    def restart(self) -> None:
        self.element.reset()
        self._origin = None
        self._release_pending = True  # _releases: a reset for each trip still standing, if any

    def _releases(self, sample: int) -> tuple[Decision, ...]:
        """Resets of every trip still standing as published, at `sample`: after a restart the element
        asserts nothing, and a trip left standing downstream would hide the element's next trip (the
        consumers see no change) and hold a breaker's trip input for an element that no longer asserts it."""
        out = tuple(Decision(TripEvent(element, 0, 0.0, tuple(sorted(loops)), False, criterion), sample, test)
                    for (element, test), (loops, criterion) in self._standing.items() if loops)
        self._standing.clear()
        self._release_pending = False
        return out

    def _publishing(self, made: tuple[Decision, ...]) -> tuple[Decision, ...]:
        for d in made:
            loops, _ = self._standing.setdefault((d.event.element, d.test), (set(), d.event.criterion))
            (loops.update if d.event.operate else loops.difference_update)(d.event.loops)
        return made

    def reject(self, reason: str) -> None:
        """A message of the stream could not be read at all."""
        self.guard.reject(reason)
        self.restart()

    def check_stall(self, now_s: float) -> str | None:
        """The stall reason when the stream has just stalled (the element keeps its memory: see guard)."""
        return self.guard.check_stall(now_s)

    def feed(self, batch: SampleBatch, arrival_s: float = 0.0) -> ChannelOutput:
        if batch.sample_rate_hz != self.settings.fs_hz:
            # The element is set for the stream's rate; a rate it cannot use blocks it.
            try:
                settings = build_settings(self.kind, self.values, batch.sample_rate_hz)
            except ValueError as exc:
                self.restart()
                return ChannelOutput(GuardDecision(Verdict.RESET_AND_DROP, f"sampling rate {batch.sample_rate_hz} "
                                                   f"Hz not usable: {exc}", False, True))
            self._configure(settings)
        decision = self.guard.judge(batch, arrival_s)
        if decision.verdict is not Verdict.PROCESS:
            self.restart()
        released = self._releases(batch.first_sample) if self._release_pending else ()
        if decision.verdict is Verdict.RESET_AND_DROP:
            return ChannelOutput(decision, released)
        if self._origin is None:
            self._origin = batch.first_sample
        out = self.element.process(batch.v, batch.i)
        events = self.relay_kind.events(out, self.criterion)
        made = tuple(Decision(e, self._origin + e.sample, decision.test) for e in events)
        if decision.blocked:
            # The element re-arms on its own memory; the guard's block is a second lock.
            return ChannelOutput(decision, released, out, made)
        return ChannelOutput(decision, released + self._publishing(made), out)
