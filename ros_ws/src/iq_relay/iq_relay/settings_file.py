"""Relay settings as files: which relays run, of which kind, set how.

A relays file is a ROS 2 parameters file (the `--ros-args --params-file` format):
each top-level key is a relay node's name (and its relay id), its
`ros__parameters` hold `kind` (td21 or quad), the CT and VT ratios and the
relay node's own parameters (iq_relay.nodes.relay; the quadrilateral's zones
nested as `zone1: {reach: ...}` or flat as `zone1.reach`):

    td21_time:
      ros__parameters:
        kind: td21
        vt_ratio: 1.0        # primary / secondary; 1: the stream is in primary values
        ct_ratio: 1.0
        criterion: time
        f_hz: 50.0           # nominal frequency: wins over a COMTRADE record's lf
        r1_ohm: 7.14         # line totals, primary
        ...

Settings are written in primary values (Ω, V, A of the line). With CT and VT
ratios other than 1 the stream is taken to be in secondary values, and the
relay is set in secondary ones: impedances (R, L, blinders) × CT/VT,
voltages (dv pickup, E_th) / VT, currents (di pickup, I_min) / CT, which is
what `load_relays` hands to the nodes. A setting the file leaves out is the
core's default for the lab's line (iq_relay.channel.default_values).

`load_relays` checks every value before anything starts: a bad one is a
`SettingsFileError` of one line naming the file, the relay, the setting and
its range. `scripts/settings` (main below) derives a file for any line by the
rules of iq_relay/core/_settings.py (TD21Settings.from_line,
QuadSettings.from_line); given the sources' impedances (--source-z1 ...), the
quadrilateral's zone shapes by those rules too (iq_relay/zone_rules.py).
"""

from __future__ import annotations

import argparse
import cmath
import math
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from iq_common.errors import LabError
from iq_relay.launch import Relay
from iq_relay.line import LAB_LINE, ProtectedLine, nominal_fs_hz

# The relay cores (numba, scipy) are imported where they are used: a tool's command line is checked, and
# Ctrl-C handled, before those imports take their seconds (tests/test_cli_failures.py).

__all__ = ["SettingsFileError", "DEFAULT_RELAYS_FILE", "default_relays_file", "load_relays", "relays_of", "derive",
           "dump", "relays_frequency", "main"]

NOMINAL_FREQUENCIES = (50.0, 60.0)  # the power systems' nominal frequencies (IEC 60038)
RATIO_RANGE = (1.0, 1e5)  # a VT or CT steps down (1: primary values); 1150 kV / 110 V is about 1e4
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")  # a ROS node name without namespace
# How a setting scales from primary to secondary values (see the module doc).
_IMPEDANCE = {"r1_ohm", "l1_h", "r0_ohm", "l0_h", "r_lg_ohm", "r_ll_ohm", "r_left_ohm"}
_VOLTAGE = {"dv_pickup_v", "e_threshold_vs"}
_CURRENT = {"di_pickup_a", "i_min_a"}
_MILE_KM = 1.609344  # international mile
# iq_relay.zone_rules.RF_DESIGN_OHM (not imported before the command line is checked: it takes scipy; a test
# holds the two equal).
RF_DESIGN_DEFAULT = 15.0
RF_DESIGN_RANGE = (0.0, 1e4)  # ohms, primary; the upper end is scripts/run's largest --rf
EXPORT_RANGE = (-10.0, 10.0)  # pu of the nominal power; the load flow refuses what the line cannot carry
ZONE_SHAPES = ("tilt_deg", "tilt_lg_deg", "r_ll_ohm", "r_lg_ohm", "r_left_ohm")  # what iq_relay.zone_rules sets


class SettingsFileError(LabError, ValueError):
    """A relays file that cannot be used; the message is one line and says why."""


def default_relays_file() -> Path:
    """The lab's relays file: config/lab_relays.yaml of the iq_relay package (source tree or installed share)."""
    here = Path(__file__).resolve().parent.parent / "config" / "lab_relays.yaml"
    if here.exists():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("iq_relay")) / "config" / "lab_relays.yaml"
    except Exception:  # noqa: BLE001 - not installed with ament: the source-tree path, which then says it is missing
        return here


DEFAULT_RELAYS_FILE = default_relays_file()


def _flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _coerce(where: str, name: str, value: Any, default: Any) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise SettingsFileError(f"{where}: {name} = {value!r} must be true or false")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise SettingsFileError(f"{where}: {name} = {value!r} must be a string")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SettingsFileError(f"{where}: {name} = {value!r} must be a number")
    if isinstance(default, int):
        if isinstance(value, float) and not value.is_integer():
            raise SettingsFileError(f"{where}: {name} = {value!r} must be a whole number")
        return int(value)
    return float(value)


def _ratio(where: str, name: str, value: Any) -> float:
    value = _coerce(where, name, value, 1.0)
    lo, hi = RATIO_RANGE
    if not (math.isfinite(value) and lo <= value <= hi):
        raise SettingsFileError(f"{where}: {name} = {value!r} is out of range; allowed: [{lo:g}, {hi:g}] "
                                "(primary / secondary; 1 for a stream in primary values)")
    return value


def _check(where: str, kind: str, values: Mapping[str, Any], fs_hz: float) -> None:
    """The cores' validation, its message prefixed with where (a zone's message also names the zone)."""
    from iq_relay.channel import build_settings

    try:
        build_settings(kind, values, fs_hz)
    except ValueError as exc:
        text = str(exc)
        if text.startswith("ZoneSettings."):
            from iq_relay.core import ZoneSettings

            for zone in sorted({k.split(".", 1)[0] for k in values if "." in k}):
                try:
                    ZoneSettings(**{k.split(".", 1)[1]: v for k, v in values.items() if k.startswith(zone + ".")})
                except ValueError:
                    text = text.replace("ZoneSettings.", f"{zone}.", 1)
                    break
        text = re.sub(r"^(TD21|Quad|FrontEnd)Settings\.", "", text)
        raise SettingsFileError(f"{where}: {text}") from None


def _entry(path: Path, name: Any, body: Any, fs_hz: float | None) -> tuple[Relay, dict[str, Any]]:
    where = f"{path}: relay {name!r}"
    if not isinstance(name, str) or not _NAME.match(name):
        raise SettingsFileError(f"{where}: a relay's name is its ROS node name: letters, digits and _, "
                                "not starting with a digit")
    if not isinstance(body, Mapping) or set(body) != {"ros__parameters"} or not isinstance(body["ros__parameters"],
                                                                                            Mapping):
        raise SettingsFileError(f"{where}: expected `{name}: {{ros__parameters: {{kind: ..., ...}}}}`")
    given = _flatten(body["ros__parameters"])
    kind = given.pop("kind", None)
    from iq_relay.channel import default_values
    from iq_relay.kinds import KIND_NAMES

    if kind not in KIND_NAMES:
        raise SettingsFileError(f"{where}: kind = {kind!r}; choose one of {', '.join(KIND_NAMES)}")
    vt = _ratio(where, "vt_ratio", given.pop("vt_ratio", 1.0))
    ct = _ratio(where, "ct_ratio", given.pop("ct_ratio", 1.0))
    defaults = default_values(kind)
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise SettingsFileError(f"{where}: unknown setting {unknown[0]!r} for a {kind} relay; its settings are "
                                + ", ".join(sorted(defaults)))
    primary = {k: _coerce(where, k, v, defaults[k]) for k, v in given.items()}
    merged = {**defaults, **primary}
    if any(isinstance(v, float) and not math.isfinite(v) for v in merged.values()):
        bad = next(k for k, v in merged.items() if isinstance(v, float) and not math.isfinite(v))
        raise SettingsFileError(f"{where}: {bad} = {merged[bad]!r} must be a finite number")
    if merged["f_hz"] not in NOMINAL_FREQUENCIES:
        raise SettingsFileError(f"{where}: f_hz = {merged['f_hz']!r} is out of range; allowed: 50 or 60 (Hz, the "
                                "nominal frequency)")
    _check(where, kind, merged, fs_hz or nominal_fs_hz(merged["f_hz"]))
    secondary = dict(merged)
    for k, v in merged.items():
        leaf = k.rsplit(".", 1)[-1]
        if leaf in _IMPEDANCE:
            secondary[k] = v * ct / vt
        elif leaf in _VOLTAGE:
            secondary[k] = v / vt
        elif leaf in _CURRENT:
            secondary[k] = v / ct
    if (vt, ct) != (1.0, 1.0):
        _check(where + " (in secondary values)", kind, secondary, fs_hz or nominal_fs_hz(merged["f_hz"]))
    return Relay(name, kind, secondary), {"kind": kind, "vt_ratio": vt, "ct_ratio": ct, **merged}


def load_relays(path: str | Path, fs_hz: float | None = None) -> tuple[Relay, ...]:
    """The relays of a relays file, their params as the nodes take them (secondary values with ratios).

    Every value is checked (at fs_hz, or at the rate a relay of its nominal frequency starts with);
    SettingsFileError, one line, names what is wrong."""
    return tuple(relay for relay, _ in _load(Path(path), fs_hz))


def relays_of(doc: Mapping[str, Any], where: str = "derived settings") -> tuple[Relay, ...]:
    """The relays of a relays document (what `derive` gives), checked as a file's are."""
    return tuple(_entry(Path(where), name, body, None)[0] for name, body in doc.items())


def _load(path: Path, fs_hz: float | None) -> list[tuple[Relay, dict[str, Any]]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise SettingsFileError(f"{path}: cannot read the relays file: {exc.strerror or exc}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" line {mark.line + 1}" if mark is not None else ""
        raise SettingsFileError(f"{path}{at}: not YAML: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(doc, Mapping) or not doc:
        raise SettingsFileError(f"{path}: expected one top-level key per relay (`NAME: {{ros__parameters: "
                                "{kind: td21|quad, ...}}`)")
    return [_entry(path, name, body, fs_hz) for name, body in doc.items()]


def relays_frequency(relays: Sequence[Relay]) -> float:
    """The nominal frequency the relays are set for (SettingsFileError when they disagree)."""
    from iq_relay.channel import default_values

    found = sorted({float(r.params.get("f_hz", default_values(r.kind)["f_hz"])) for r in relays})
    if len(found) != 1:
        raise SettingsFileError(f"the relays are set for different nominal frequencies: {found} Hz")
    return found[0]


# --- deriving a file ------------------------------------------------------------------------------------

def _get(obj: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def derive(line: ProtectedLine, *, v_nominal_ll_v: float, s_nominal_va: float, vt_ratio: float = 1.0,
           ct_ratio: float = 1.0, overrides: Mapping[str, Any] | None = None,
           zones: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The relays document for `line`: TD21 (time and threshold criteria) and the quadrilateral, every
    value by the cores' from_line rules at the given nominal voltage and power, the quadrilateral's zone
    shapes replaced by `zones` (flat names, `zone1.tilt_deg`: iq_relay.zone_rules.ZoneRules.values()),
    then `overrides` (flat names, applied to every relay that has the setting)."""
    from iq_relay.channel import default_values
    from iq_relay.core import QuadSettings, TD21Settings

    fs = nominal_fs_hz(line.f_hz)
    common = dict(f_hz=line.f_hz, v_nominal_ll_v=v_nominal_ll_v, s_nominal_va=s_nominal_va)
    made = {"td21": TD21Settings.from_line(line, fs, **common), "quad": QuadSettings.from_line(line, fs, **common)}
    overrides = dict(overrides or {})
    zones = dict(zones or {})
    unknown = sorted(set(zones) - set(default_values("quad")))
    if unknown:
        raise SettingsFileError(f"zone shape {unknown[0]!r}: the quadrilateral has no such setting")
    for name in overrides:
        if not any(name in default_values(kind) for kind in made):
            raise SettingsFileError(f"--set {name}: no relay has such a setting")
    doc: dict[str, Any] = {}
    for relay_id, kind, extra in (("td21_time", "td21", {"criterion": "time"}),
                                  ("td21_threshold", "td21", {"criterion": "threshold"}), ("quad", "quad", {})):
        defaults = default_values(kind)
        flat = {name: type(defaults[name])(_get(made[kind], name)) for name in defaults}
        flat.update(extra)
        flat.update({k: type(defaults[k])(v) for k, v in zones.items() if k in defaults})  # the zone shapes
        flat.update({k: v for k, v in overrides.items() if k in defaults})
        params: dict[str, Any] = {"kind": kind, "vt_ratio": float(vt_ratio), "ct_ratio": float(ct_ratio)}
        for name, value in flat.items():
            if "." in name:
                zone, leaf = name.split(".", 1)
                params.setdefault(zone, {})[leaf] = value
            else:
                params[name] = value
        doc[relay_id] = {"ros__parameters": params}
    return doc


def dump(doc: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    return "".join(f"# {line}\n" if line else "#\n" for line in header) + yaml.safe_dump(dict(doc), sort_keys=False)


def _complex(text: str, option: str, *, source: bool = False) -> complex:
    """R+jX; a line's R and X both > 0, a source's R >= 0 (a transformer's leakage is all X) and X > 0."""
    compact = text.replace(" ", "").replace("i", "j")
    compact = re.sub(r"([+-])j([0-9.]+(?:[eE][+-]?[0-9]+)?)$", r"\1\2j", compact)  # R+jX as Python's R+Xj
    try:
        z = complex(compact)
    except ValueError:
        raise SettingsFileError(f"{option} {text!r}: expected R+jX in ohms, e.g. 7.14+j43.5") from None
    if source and not (z.real >= 0 and z.imag > 0 and cmath.isfinite(z)):
        raise SettingsFileError(f"{option} {text!r}: R must be >= 0 and X positive, both finite")
    if not source and not (z.real > 0 and z.imag > 0 and cmath.isfinite(z)):
        raise SettingsFileError(f"{option} {text!r}: R and X must both be positive and finite")
    return z


def _number(text: str, option: str, lo: float, hi: float, what: str, *, open_lo: bool = False) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SettingsFileError(f"{option} {text!r}: expected a number ({what})") from None
    if not (math.isfinite(value) and (lo < value if open_lo else lo <= value) and value <= hi):
        bounds = f"{'(' if open_lo else '['}{lo:g}, {hi:g}]"
        raise SettingsFileError(f"{option} {text} is out of range; allowed: {bounds} ({what})")
    return value


def _ratio_text(text: str, option: str) -> float:
    try:
        if ":" in text or "/" in text:
            a, b = re.split(r"[:/]", text, maxsplit=1)
            value = float(a) / float(b)
        else:
            value = float(text)
    except (ValueError, ZeroDivisionError):
        raise SettingsFileError(f"{option} {text!r}: expected a ratio, e.g. 2000 or 220000:110") from None
    lo, hi = RATIO_RANGE
    if not (math.isfinite(value) and lo <= value <= hi):
        raise SettingsFileError(f"{option} {text!r} = {value:g} is out of range; allowed: [{lo:g}, {hi:g}]")
    return value


def _override(text: str) -> tuple[str, Any]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise SettingsFileError(f"--set {text!r}: expected NAME=VALUE, e.g. zone1.r_lg_ohm=1.5")
    return name.strip(), yaml.safe_load(value)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="scripts/settings", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Derive a relays file (TD21 time and threshold, quadrilateral) for a line, by the rules of "
                    "iq_relay/core/_settings.py (from_line).",
        epilog="Impedances are R+jX in ohms (j or i), primary values: line totals, or per km or per mile with "
               "--per. Ratios are primary/secondary: 2000, 2000:1 or 220000/110. Settings are written in primary "
               "values; with ratios other than 1 the relays take the stream as secondary values and set "
               "themselves in secondary ones (impedances × CT/VT, voltages / VT, currents / CT).\n\n"
               "  scripts/settings --lab --out relays.yaml\n"
               "  scripts/settings --line-z1 0.3061+j0.6271 --line-z0 0.7736+j1.9372 --per mile --length 2 "
               "--f 60 --v-nominal-kv 4.16 --s-nominal-mva 5 --set zone1.r_lg_ohm=1.5 --out feeder.yaml\n\n"
               "With --source-z1/--source-z0 (and, for a line fed from both ends, --remote-z1/--remote-z0) the "
               "quadrilateral's tilts and blinders follow the rules of core/_settings.py for this line "
               "(iq_relay/zone_rules.py); without them they are the lab line's, to be reviewed.")
    p.add_argument("--lab", action="store_true", help="the lab's 220 kV line (iq_relay.line.LAB_LINE) and its "
                   "nominal voltage and power: the shipped config/lab_relays.yaml")
    p.add_argument("--line-z1", metavar="R+jX", help="positive-sequence impedance of the line")
    p.add_argument("--line-z0", metavar="R+jX", help="zero-sequence impedance of the line")
    p.add_argument("--per", choices=("total", "km", "mile"), default="total",
                   help="the impedances are line totals (default), per km or per mile")
    p.add_argument("--length", type=float, metavar="KM", help="line length, km")
    p.add_argument("--f", type=float, metavar="HZ", help="nominal frequency: 50 or 60")
    p.add_argument("--v-nominal-kv", type=float, default=220.0, metavar="KV",
                   help="nominal line-to-line voltage, kV (pickups, E_th; default 220)")
    p.add_argument("--s-nominal-mva", type=float, default=300.0, metavar="MVA",
                   help="nominal power, MVA (current pickups, I_min; default 300)")
    p.add_argument("--vt", default="1", metavar="RATIO", help="VT ratio, primary/secondary (default 1: primary values)")
    p.add_argument("--ct", default="1", metavar="RATIO", help="CT ratio, primary/secondary (default 1)")
    p.add_argument("--source-z1", metavar="R+jX", help="the source behind the relay, positive (= negative) "
                   "sequence, as seen at the relay bus: with --source-z0 the quadrilateral's zone shapes are derived "
                   "for this line (iq_relay/zone_rules.py)")
    p.add_argument("--source-z0", metavar="R+jX", help="the source behind the relay, zero sequence, at the relay "
                   "bus (what feeds earth-fault current there, e.g. a grounded transformer's leakage)")
    p.add_argument("--remote-z1", metavar="R+jX", help="the source at the far bus, positive sequence (with "
                   "--remote-z0; without them the line is radial)")
    p.add_argument("--remote-z0", metavar="R+jX", help="the source at the far bus, zero sequence")
    p.add_argument("--export-pu", metavar="P", help="pre-fault power from the relay bus into the line, pu of "
                   "--s-nominal-mva (relay bus at nominal voltage, remote EMF 1 pu; default 1: exporting, the "
                   "case the tilt is for)")
    p.add_argument("--rf-design", metavar="OHMS", help="design fault resistance per faulted phase, primary "
                   f"ohms (default {RF_DESIGN_DEFAULT:g}, the lab's)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a setting in every relay that has it (e.g. zone1.r_lg_ohm=1.5, reach=0.85); "
                        "repeatable")
    p.add_argument("--note", action="append", default=[], metavar="TEXT",
                   help="a line for the file's header (where the data come from); repeatable")
    p.add_argument("--out", required=True, type=Path, help="the relays file to write")
    return p


def _line_from(args: argparse.Namespace) -> tuple[ProtectedLine, float, float]:
    if args.lab:
        if args.line_z1 or args.line_z0 or args.length is not None or args.f is not None:
            raise SettingsFileError("--lab is the lab's line: give no --line-z1, --line-z0, --length or --f with it")
        return LAB_LINE, 220e3, 300e6
    missing = [o for o, v in (("--line-z1", args.line_z1), ("--line-z0", args.line_z0), ("--length", args.length),
                              ("--f", args.f)) if v is None]
    if missing:
        raise SettingsFileError(f"missing {', '.join(missing)} (or --lab for the lab's line)")
    if args.f not in (50.0, 60.0):
        raise SettingsFileError(f"--f {args.f:g} is out of range; allowed: 50 or 60 (Hz)")
    if not (math.isfinite(args.length) and 0.0 < args.length <= 2000.0):
        raise SettingsFileError(f"--length {args.length:g} is out of range; allowed: (0, 2000] km")
    for option, value in (("--v-nominal-kv", args.v_nominal_kv), ("--s-nominal-mva", args.s_nominal_mva)):
        if not (math.isfinite(value) and 0.0 < value <= 2000.0):
            raise SettingsFileError(f"{option} {value:g} is out of range; allowed: (0, 2000]")
    z1, z0 = _complex(args.line_z1, "--line-z1"), _complex(args.line_z0, "--line-z0")
    if args.per == "total":
        z1_t, z0_t = z1, z0
    else:
        per = _MILE_KM if args.per == "mile" else 1.0
        z1_t, z0_t = z1 / per * args.length, z0 / per * args.length
    w = 2.0 * math.pi * args.f
    line = ProtectedLine(r1_ohm_per_km=z1_t.real / args.length, l1_h_per_km=z1_t.imag / w / args.length,
                         r0_ohm_per_km=z0_t.real / args.length, l0_h_per_km=z0_t.imag / w / args.length,
                         length_km=args.length, f_hz=args.f)
    return _Totals(line, z1_t, z0_t, w), args.v_nominal_kv * 1e3, args.s_nominal_mva * 1e6


class _Totals(ProtectedLine):
    """A line whose totals are the given impedances exactly (not per-km value × length, rounded twice)."""

    def __init__(self, line: ProtectedLine, z1: complex, z0: complex, w: float) -> None:
        for name in ("r1_ohm_per_km", "l1_h_per_km", "r0_ohm_per_km", "l0_h_per_km", "length_km", "f_hz"):
            object.__setattr__(self, name, getattr(line, name))
        object.__setattr__(self, "_totals", (z1.real, z1.imag / w, z0.real, z0.imag / w))

    r1_ohm = property(lambda self: self._totals[0])
    l1_h = property(lambda self: self._totals[1])
    r0_ohm = property(lambda self: self._totals[2])
    l0_h = property(lambda self: self._totals[3])


def _deg(x: float) -> str:
    return f"{round(x, 2) + 0.0:.2f}"  # + 0.0: no "-0.00" for an angle that is zero to rounding


def _ohm(z: complex) -> str:
    return f"{z.real:.6g}{'+' if z.imag >= 0 else '-'}j{abs(z.imag):.6g}"


def _zone_rules(args: argparse.Namespace, line: ProtectedLine, v_nominal: float, s_nominal: float,
                overrides: Mapping[str, Any]) -> tuple[dict[str, float], list[str]]:
    """The zone shapes by iq_relay.zone_rules from the source options, and the header lines that state them
    (without a source: none, and a line saying the shapes are the lab line's unless --lab or --set gave them)."""
    for a, va, b, vb in (("--source-z1", args.source_z1, "--source-z0", args.source_z0),
                         ("--remote-z1", args.remote_z1, "--remote-z0", args.remote_z0)):
        if (va is None) != (vb is None):
            given, other = (a, b) if vb is None else (b, a)
            raise SettingsFileError(f"{given} without {other}: give both of the source's sequence impedances")
    if args.source_z1 is None:
        for option, value in (("--remote-z1", args.remote_z1), ("--export-pu", args.export_pu),
                              ("--rf-design", args.rf_design)):
            if value is not None:
                raise SettingsFileError(f"{option} is for the zone rules: it needs --source-z1 and --source-z0")
        left = [f"{zone}.{name}" for zone in ("zone1", "zone2") for name in ZONE_SHAPES
                if f"{zone}.{name}" not in overrides]
        if args.lab or not left:
            return {}, []
        which = ("The quadrilateral's zone shapes (tilts, right and left blinders)"
                 if len(left) == 2 * len(ZONE_SHAPES) else f"The zone shapes not set by --set ({', '.join(left)})")
        return {}, [f"{which} are the lab line's (QUAD_ZONE1/QUAD_ZONE2 of iq_relay/core/_settings.py), not "
                    "derived for this line: review them, or give --source-z1/--source-z0 (and --remote-z1/"
                    "--remote-z0) to derive them by the same rules (iq_relay/zone_rules.py)."]
    if args.export_pu is not None and args.remote_z1 is None:
        raise SettingsFileError("--export-pu needs a remote source (--remote-z1 and --remote-z0): a radial line "
                                "is set at no load")
    zs1 = _complex(args.source_z1, "--source-z1", source=True)
    zs0 = _complex(args.source_z0, "--source-z0", source=True)
    zr1 = None if args.remote_z1 is None else _complex(args.remote_z1, "--remote-z1", source=True)
    zr0 = None if args.remote_z0 is None else _complex(args.remote_z0, "--remote-z0", source=True)
    export = 1.0 if args.export_pu is None else _number(args.export_pu, "--export-pu", *EXPORT_RANGE,
                                                        "pu of --s-nominal-mva, into the line")
    rf = RF_DESIGN_DEFAULT if args.rf_design is None else _number(
        args.rf_design, "--rf-design", *RF_DESIGN_RANGE, "ohms per faulted phase", open_lo=True)
    reach = overrides.get("zone1.reach", 0.8)  # zone 1 is set from faults at its reach
    if isinstance(reach, bool) or not isinstance(reach, (int, float)):
        reach = 0.8  # not a number: load_relays refuses it below, in the words it uses for every setting
    elif not 0.0 < reach < 1.0:
        raise SettingsFileError(f"--set zone1.reach={reach!r}: the zone rules set zone 1 from faults at its "
                                "reach, which must lie on the line: (0, 1)")
    from iq_relay.zone_rules import ZoneRuleError, zone_rules

    w = 2.0 * math.pi * line.f_hz
    try:
        rules = zone_rules(complex(line.r1_ohm, w * line.l1_h), complex(line.r0_ohm, w * line.l0_h), zs1_ohm=zs1,
                           zs0_ohm=zs0, zr1_ohm=zr1, zr0_ohm=zr0, export_pu=export, rf_design_ohm=rf,
                           v_nominal_ll_v=v_nominal, s_nominal_va=s_nominal, zone1_point=float(reach))
    except ZoneRuleError as exc:
        flag = {"export_pu": "--export-pu", "zs1_ohm": "--source-z1", "zs0_ohm": "--source-z0",
                "zr1_ohm": "--remote-z1", "zr0_ohm": "--remote-z0", "rf_design_ohm": "--rf-design"}.get(exc.parameter)
        text = str(exc)
        if flag is None:
            raise SettingsFileError(f"the zone rules: {text}") from None
        raise SettingsFileError(flag + text[len(exc.parameter):] if text.startswith(exc.parameter)
                                else f"{flag}: {text}") from None
    if zr1 is None or zr0 is None:
        system = "no remote source (radial: set at no load, no infeed)"
    else:
        system = (f"remote source Zr1 = {_ohm(zr1)} Ω, Zr0 = {_ohm(zr0)} Ω, exporting {export:g} pu "
                  f"({export * s_nominal / 1e6:.6g} MW) with the relay bus at nominal voltage and the remote EMF 1 pu")
    default = " (the default, the lab's)" if args.rf_design is None else ""
    header = [f"Zone shapes (tilts, right and left blinders): iq_relay/zone_rules.py, the rules above QUAD_ZONE1 "
              f"in iq_relay/core/_settings.py, for source Zs1 = {_ohm(zs1)} Ω, Zs0 = {_ohm(zs0)} Ω at the relay "
              f"bus, {system}; R_f,design = {rf:g} Ω{default}; steps {rules.angle_step_deg:g}°, right blinders "
              f"{rules.right_step_ohm:g} Ω, left {rules.left_step_ohm:g} Ω (the lab's ohm steps scaled with |Z1|)."]
    for name, where in (("zone1", "its reach"), ("zone2", "the remote bus")):
        z = getattr(rules, name)
        header.append(
            f"{name}, faults at m = {z.rule_point:g} ({where}): LL loops (BC, BCG, ABCG) most negative "
            f"arg(I_F/I_loop) {_deg(z.arg_ll_deg)}° -> tilt_deg {z.tilt_deg:g}, max R_f·|I_F/I_loop| "
            f"{z.seen_ll_ohm:.4g} Ω (+20 %: {1.2 * z.seen_ll_ohm:.4g}) -> r_ll_ohm {z.r_ll_ohm:g}; LG loops (AG) "
            f"{_deg(z.arg_lg_deg)}° -> tilt_lg_deg {z.tilt_lg_deg:g}, {z.seen_lg_ohm:.4g} Ω (+20 %: "
            f"{1.2 * z.seen_lg_ohm:.4g}) -> r_lg_ohm {z.r_lg_ohm:g}; 20 % of X1 {z.left_ohm:.4g} Ω -> r_left_ohm "
            f"{z.r_left_ohm:g}.")
    capped = ", ".join(f"{name} {rule:g} -> {cap:g} Ω" for name, rule, cap in rules.capped)
    header.append(f"Load encroachment: blinders inside 0.8·V²/S = {rules.load_limit_ohm:.4g} Ω; "
                  + (f"CAPPED there: {capped}." if capped else "no blinder capped."))
    return rules.values(), header


def _without_notes(argv: Sequence[str]) -> list[str]:
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--note":
            skip = True
        elif not arg.startswith("--note="):
            out.append(arg)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        line, v_nominal, s_nominal = _line_from(args)
        vt, ct = _ratio_text(args.vt, "--vt"), _ratio_text(args.ct, "--ct")
        overrides = dict(_override(t) for t in args.set)
        zones, zone_header = _zone_rules(args, line, v_nominal, s_nominal, overrides)
        doc = derive(line, v_nominal_ll_v=v_nominal, s_nominal_va=s_nominal, vt_ratio=vt, ct_ratio=ct,
                     overrides=overrides, zones=zones)
        zone_source = ("zone reaches and delays QUAD_ZONE1/QUAD_ZONE2, zone shapes as below" if zones else
                       "zones QUAD_ZONE1/QUAD_ZONE2 and their reasons")
        header = [*args.note,
                  "Derived by: scripts/settings " + " ".join(_without_notes(sys.argv[1:] if argv is None else argv)),
                  f"Line: Z1 = {line.r1_ohm:.6g}+j{2 * math.pi * line.f_hz * line.l1_h:.6g} Ω, "
                  f"Z0 = {line.r0_ohm:.6g}+j{2 * math.pi * line.f_hz * line.l0_h:.6g} Ω (totals, primary), "
                  f"{line.length_km:g} km, {line.f_hz:g} Hz; nominal {v_nominal / 1e3:g} kV, {s_nominal / 1e6:g} MVA.",
                  "Rules: iq_relay/core/_settings.py (TD21Settings.from_line: pickups 5 % of nominal peak voltage "
                  "and 10 % of nominal peak current, E_th 10 % of nominal peak voltage for half a cycle; "
                  f"QuadSettings.from_line: I_min 10 % of nominal current, {zone_source}), then the --set "
                  "overrides above.",
                  *zone_header,
                  "Values are primary; vt_ratio/ct_ratio (primary/secondary) other than 1 set the relays in "
                  "secondary values (iq_relay/settings_file.py)."]
        text = dump(doc, header)
        # The file as written must load: every value checked the way a run checks it.
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        try:
            load_relays(tmp)
        except SettingsFileError as exc:
            tmp.unlink()
            raise SettingsFileError(str(exc).replace(str(tmp), str(args.out))) from None
        tmp.replace(args.out)
    except SettingsFileError as exc:
        print(f"settings: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"settings: error: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
