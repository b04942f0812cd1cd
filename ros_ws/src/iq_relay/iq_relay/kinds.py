"""The relay kinds: one registry entry per kind, read by the channel, the relay node, the launcher and the lab.

A `RelayKind` says everything that differs between kinds: its elements, its
flat settings (field names, ROS parameter descriptions and ranges; the
defaults are the cores' own for the lab's line), how its settings object,
element and trip events are made, and the name of its node class in
`iq_relay.nodes.relay`. Adding a kind is one entry in `RELAY_KINDS`. No ROS
import (the offline sweeps use it).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, NamedTuple

from iq_relay.core import QuadElement, QuadSettings, TD21Element, TD21Settings, ZoneSettings
from iq_relay.line import LAB_LINE

__all__ = ["RelayKind", "Param", "Zone", "RELAY_KINDS", "KIND_NAMES", "relay_kind", "default_zone", "NOMINAL_FS_HZ",
           "ZONE_FIELDS"]

NOMINAL_FS_HZ = 5000.0  # SPEC §1; a channel is set for the rate its stream actually has

Param = tuple[str, str, "tuple[float, float] | None"]  # (flat name, description, ROS descriptor range)


class Zone(NamedTuple):
    """What a case is judged against for one element: a fault nearer than `reach_m` is internal (it must
    trip), and a fault shorter than the element's time delay does not require it to."""

    reach_m: float  # per unit of line length
    delay_s: float  # the zone's time delay (0: instantaneous)


@dataclass(frozen=True)
class RelayKind:
    name: str
    elements: tuple[str, ...]  # element names, in the order of a case's rows
    params: tuple[tuple[str, str, tuple[float, float] | None], ...]  # every flat setting (Param)
    defaults: Callable[[], dict[str, Any]]  # flat defaults (the cores' own, for LAB_LINE at NOMINAL_FS_HZ)
    settings: Callable[[Mapping[str, Any], float], Any]  # full flat values, fs_hz -> validated settings object
    element: Callable[[Any], Any]  # settings -> element (process(v, i) -> output)
    events: Callable[[Any, str], tuple]  # (element output, criterion) -> the trip events the node publishes
    criterion: Callable[[Any], str]  # settings -> the published criterion ("" for kinds without one)
    arm_samples: Callable[[Any], int]  # settings -> samples the element needs before it can decide
    node_class: str  # its node class in iq_relay.nodes.relay
    default_node_name: str
    fill_state: Callable[[Any, Any], None]  # (RelayState message, element output): the kind's own fields
    zones: Callable[[Any], tuple[Zone, ...]]  # settings -> each element's reach and delay, in element order

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(p[0] for p in self.params)

    def criterion_of(self, values: Mapping[str, Any]) -> str:
        """The published criterion of a relay of this kind set with (partial) flat `values`."""
        return str({**self.defaults(), **values}["criterion"]) if "criterion" in self.fields else ""


_LINE_PARAMS = (
    ("r1_ohm", "line positive-sequence resistance, line total (Ω)", (1e-4, 1e4)),
    ("l1_h", "line positive-sequence inductance, line total (H)", (1e-7, 10.0)),
    ("r0_ohm", "line zero-sequence resistance, line total (Ω)", (1e-4, 1e4)),
    ("l0_h", "line zero-sequence inductance, line total (H)", (1e-7, 10.0)),
    ("f_hz", "system frequency (Hz)", (1.0, 1000.0)),
    ("cutoff_hz", "3rd-order Butterworth anti-aliasing low-pass cut-off (Hz)", (1.0, 1e5)),
)

# --- TD21 (incremental-quantity distance, SPEC §3) -----------------------------------------------
_TD21_PARAMS = _LINE_PARAMS + (
    ("reach", "zone-1 reach m, per unit of line length, in (0, 1.5)", (0.0, 1.5)),
    ("k_restraint", "restraint factor K >= 1", (1.0, 100.0)),
    ("p_cycles", "incremental-quantity memory p, cycles >= 1", (1, 50)),
    ("t_trip_s", "time criterion: running sum above zero for this long (s)", (0.0, 1.0)),
    ("e_threshold_vs", "threshold criterion E_th (V·s)", (0.0, 1e9)),
    ("criterion", "published criterion: 'time' or 'threshold'", None),
    ("dv_pickup_v", "disturbance detector, incremental voltage pickup (V)", (0.0, 1e7)),
    ("di_pickup_a", "disturbance detector, incremental current pickup (A)", (0.0, 1e6)),
    ("freeze_memory", "freeze the memory on disturbance detection", None),
    ("hold_time_s", "how long the frozen memory is used (s)", (0.0, 10.0)),
    ("guard_s", "frozen cycles end this long before detection (s)", (0.0, 1.0)),
)
_TD21_FIELDS = tuple(p[0] for p in _TD21_PARAMS)


def _td21_defaults() -> dict[str, Any]:
    s = TD21Settings.from_line(LAB_LINE, fs_hz=NOMINAL_FS_HZ, f_hz=LAB_LINE.f_hz)
    return {name: getattr(s, name) for name in _TD21_FIELDS}


def _td21_settings(values: Mapping[str, Any], fs_hz: float) -> TD21Settings:
    return TD21Settings(fs_hz=fs_hz, **{name: values[name] for name in _TD21_FIELDS})


def _td21_state(msg: Any, out: Any) -> None:
    msg.psi_op = out.psi_op[-1].tolist()
    msg.psi_rst = out.psi_rst[-1].tolist()
    msg.running_sum = out.running_sum[-1].tolist()
    msg.window_expired = bool(out.window_expired)


# --- quadrilateral distance (SPEC §4) ------------------------------------------------------------
ZONE_FIELDS = ("reach", "tilt_deg", "tilt_lg_deg", "r_lg_ohm", "r_ll_ohm", "r_left_ohm", "delay_s", "dir_min_deg",
               "dir_max_deg")
_ZONES = ("zone1", "zone2")
_ZONE_BOUNDS = {"reach": (0.0, 1.5), "tilt_deg": (-45.0, 45.0), "tilt_lg_deg": (-45.0, 45.0), "r_lg_ohm": (0.0, 1e4),
                "r_ll_ohm": (0.0, 1e4), "r_left_ohm": (0.0, 1e4), "delay_s": (0.0, 10.0),
                "dir_min_deg": (-90.0, 180.0), "dir_max_deg": (-90.0, 180.0)}
_QUAD_OWN = (
    ("i_min_a", "loop current supervision, A RMS", (0.0, 1e5)),
    ("mimic", "mimic (DC-offset) filter on the currents", None),
    ("phase_selection", "release the ground loops by residual current and the I2/I0 angle", None),
    ("residual_ratio", "ground loops need |3I0| >= this x the largest phase current", (1e-6, 0.999)),
)
_QUAD_FIELDS = tuple(p[0] for p in _LINE_PARAMS + _QUAD_OWN)
_QUAD_PARAMS = _LINE_PARAMS + _QUAD_OWN + tuple(
    (f"{zone}.{name}", f"{zone}: {name}", _ZONE_BOUNDS[name]) for zone in _ZONES for name in ZONE_FIELDS)


def _quad_defaults() -> dict[str, Any]:
    q = QuadSettings.from_line(LAB_LINE, fs_hz=NOMINAL_FS_HZ, f_hz=LAB_LINE.f_hz)
    values: dict[str, Any] = {name: getattr(q, name) for name in _QUAD_FIELDS}
    for zone in _ZONES:
        values.update({f"{zone}.{name}": float(getattr(getattr(q, zone), name)) for name in ZONE_FIELDS})
    return values


def _quad_settings(values: Mapping[str, Any], fs_hz: float) -> QuadSettings:
    zones = {zone: ZoneSettings(**{name: values[f"{zone}.{name}"] for name in ZONE_FIELDS}) for zone in _ZONES}
    return QuadSettings(fs_hz=fs_hz, **{name: values[name] for name in _QUAD_FIELDS}, **zones)  # type: ignore[arg-type]


def _quad_state(msg: Any, out: Any) -> None:
    z = out.apparent_impedance[-1]
    msg.r_ohm = z.real.tolist()
    msg.x_ohm = z.imag.tolist()


RELAY_KINDS: dict[str, RelayKind] = {k.name: k for k in (
    RelayKind("td21", ("td21.zone1",), _TD21_PARAMS, _td21_defaults, _td21_settings, TD21Element,
              events=lambda out, criterion: out.trips(criterion), criterion=lambda s: str(s.criterion),
              arm_samples=lambda s: s.frontend.arm_samples, node_class="TD21RelayNode",
              default_node_name="td21_relay", fill_state=_td21_state,
              zones=lambda s: (Zone(float(s.reach), 0.0),)),
    RelayKind("quad", ("quad.zone1", "quad.zone2"), _QUAD_PARAMS, _quad_defaults, _quad_settings, QuadElement,
              events=lambda out, criterion: out.events, criterion=lambda s: "",
              arm_samples=lambda s: s.arm_samples, node_class="QuadRelayNode",
              default_node_name="quad_relay", fill_state=_quad_state,
              zones=lambda s: tuple(Zone(float(z.reach), float(z.delay_s)) for z in (s.zone1, s.zone2))),
)}
KIND_NAMES = tuple(RELAY_KINDS)


def relay_kind(name: str) -> RelayKind:
    """The registry entry of a kind (ValueError naming the kinds there are)."""
    try:
        return RELAY_KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown relay kind {name!r}; choose one of {KIND_NAMES}") from None


@cache
def _default_zones() -> dict[str, Zone]:
    zones: dict[str, Zone] = {}
    for k in RELAY_KINDS.values():
        zones.update(zip(k.elements, k.zones(k.settings(k.defaults(), NOMINAL_FS_HZ))))
    return zones


def default_zone(element: str) -> Zone | None:
    """The reach and delay an element has with its kind's default settings (None: no kind has it): what a
    case is judged against when the element's relay never said its own (iq_relay.comparison.judge)."""
    return _default_zones().get(element)
