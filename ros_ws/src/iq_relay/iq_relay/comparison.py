"""Relay comparison: one tidy row per case and relay element, judged against the known fault.

The same judgement serves the live comparison logger, replays and offline
sweeps, so a number in a table means the same thing wherever it came from.
No ROS import.

Expected outcome of an element with reach m_reach (per unit of line length, as
its relay is set: each element is judged against its own zone) for a fault at m_f: "internal" when m_f < m_reach (it must trip), "external"
otherwise (it must not); a run with no fault is "no fault" (must not trip).
Verdicts: correct trip, missed trip, overreach (tripped for an external
fault), spurious trip (tripped with no fault, or before the fault began),
correct restraint. A case without ground truth (fault type "unknown": a
foreign record replayed with no expectation) is expected "unknown" and "not
judged", whatever tripped. A time-delayed element (zone 2) whose fault was gone
before its delay ran out (cleared by the breaker, or the run ended) is not
judged: expected "not required", verdict "not judged"; a trip of it all the
same is a spurious trip.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from iq_relay.kinds import Zone, default_zone
from iq_relay.line import ZONE1_REACH

__all__ = ["CaseInfo", "ComparisonRow", "Zone", "judge", "case_info", "assemble_case", "element_zone", "write_rows",
           "csv_record", "row_from_csv", "format_table", "summarise", "COLUMNS", "ZONE1_REACH"]

# A delayed zone needs its delay plus one DFT window of the fault before it can be judged.
ZONE_DELAY_MARGIN_S = 0.020


@dataclass(frozen=True)
class CaseInfo:
    case_id: str
    source: str
    fault_type: str
    m_f: float
    r_f_ohm: float
    inception_deg: float
    sample_rate_hz: float
    inception_sample: int | None  # None: no fault was applied
    fault_duration_s: float | None = None  # inception to clearing (breaker) or to the end of the run


@dataclass(frozen=True)
class ComparisonRow:
    case_id: str
    source: str
    fault_type: str
    m_f: float
    r_f_ohm: float
    inception_deg: float
    relay: str
    element: str
    criterion: str
    expected: str  # "internal", "external", "no fault"
    tripped: bool
    trip_time_ms: float | None  # deciding sample minus inception sample, in ms
    verdict: str
    note: str = ""  # why an element could not decide ("no data", "blocked", "outage"), else empty


COLUMNS = tuple(f.name for f in fields(ComparisonRow))


def element_zone(element: str, zone: Zone | None = None) -> Zone:
    """What `element` is judged against: `zone` as its relay said it (RelayState, or the settings the sweep
    ran), else its kind's default (iq_relay.kinds.default_zone), else the lab's zone-1 reach, no delay."""
    return zone if zone is not None else (default_zone(element) or Zone(ZONE1_REACH, 0.0))


UNAVAILABLE = ("no data", "blocked", "outage")  # verdicts of an element that could not decide
# The fault type of a case without ground truth (a foreign record replayed with no --expect): its rows are
# expected "unknown" and "not judged", with trip times when the inception is known (--fault-at).
UNKNOWN = "unknown"


def judge(case: CaseInfo, relay: str, element: str, criterion: str, trip_sample: int | None,
          zone: Zone | None = None, complete: bool = True,
          unavailable: tuple[str, str] | None = None) -> ComparisonRow:
    """The row for one element in one case, given its first trip's deciding sample (or None).

    zone: the element's reach and delay as set (None: its kind's default, see element_zone); a fault
    nearer than the reach is internal, one that lasted less than the delay does not require a trip.

    complete=False: the data ended before the case did (a replay of an interrupted run): the verdict
    is "incomplete", whatever tripped, never that of a finished case; its expected outcome is still
    the scenario's (a fault that had not begun yet when the data ended is not "no fault").
    unavailable=(verdict, why), verdict one of UNAVAILABLE: the element could not decide in this case
    (its relay sent nothing, was blocked, or was out of service during the fault); if it did not trip
    that is its verdict, never a "correct restraint" or a "missed trip" it did not decide.
    """
    if unavailable is not None and unavailable[0] not in UNAVAILABLE:
        raise ValueError(f"unavailable verdict must be one of {UNAVAILABLE}, got {unavailable[0]!r}")
    faulted = case.fault_type != "none" and (case.inception_sample is not None or not complete)
    reach_m, delay_s = element_zone(element, zone)
    if case.fault_type == UNKNOWN:
        expected = UNKNOWN  # no ground truth (a foreign record replayed without --expect): nothing to judge by
    elif not faulted:
        expected = "no fault"
    elif delay_s > 0.0 and case.fault_duration_s is not None and case.fault_duration_s < delay_s + ZONE_DELAY_MARGIN_S:
        expected = "not required"
    else:
        expected = "internal" if case.m_f < reach_m else "external"
    tripped = trip_sample is not None
    trip_time_ms = None
    if trip_sample is not None and case.fault_type != "none" and case.inception_sample is not None:
        trip_time_ms = (trip_sample - case.inception_sample) * 1e3 / case.sample_rate_hz
    note = unavailable[1] if unavailable is not None else ""
    if not complete:
        verdict = "incomplete"
    elif unavailable is not None and not tripped:
        verdict = unavailable[0]
    elif expected == UNKNOWN:
        verdict = "not judged"
    elif expected == "not required":
        verdict = "spurious trip" if tripped else "not judged"
    elif not tripped:
        verdict = "missed trip" if expected == "internal" else "correct restraint"
    elif expected == "no fault" or (trip_time_ms is not None and trip_time_ms < 0):
        verdict = "spurious trip"
    else:
        verdict = "correct trip" if expected == "internal" else "overreach"
    return ComparisonRow(case.case_id, case.source, case.fault_type, case.m_f, case.r_f_ohm, case.inception_deg,
                         relay, element, criterion, expected, tripped, trip_time_ms, verdict, note)


def case_info(case_id: str, source: str, fault_type: str, m_f: float, r_f_ohm: float, inception_deg: float,
              sample_rate_hz: float, inception_sample: int | None, cleared_sample: int | None = None,
              end_sample: int | None = None) -> CaseInfo:
    """A case as the logger hears it and the sweep simulates it: the fault lasts from inception to the first
    breaker pole opening (cleared_sample), or to the end of the case (end_sample) if none opened; unknown
    (None) without an inception or an end."""
    end = cleared_sample if cleared_sample is not None else end_sample
    duration_s = None if inception_sample is None or end is None else (end - inception_sample) / sample_rate_hz
    return CaseInfo(case_id, source, fault_type, m_f, r_f_ohm, inception_deg, sample_rate_hz, inception_sample,
                    duration_s)


def assemble_case(case: CaseInfo, elements: Iterable[tuple[str, str, str]],
                  first_trips: Mapping[tuple[str, str, str], int], *,
                  zones: Mapping[tuple[str, str, str], Zone] | None = None, complete: bool = True,
                  unavailable: Mapping[str, tuple[str, str] | None] | None = None) -> list[ComparisonRow]:
    """The judged rows of one case, one per (relay, element, criterion) of `elements`, in their order.

    first_trips: the deciding sample of each element's first operate decision in the case (absent: it
    did not trip); zones: each element's reach and delay as set (absent: its kind's default, see
    element_zone); unavailable: per relay, why it could not decide (see judge), absent or None when it
    could. The comparison logger passes what it heard, the sweep what it simulated: the same inputs give
    the same rows.
    """
    why, set_zones = unavailable or {}, zones or {}
    return [judge(case, relay, element, criterion, first_trips.get((relay, element, criterion)),
                  zone=set_zones.get((relay, element, criterion)), complete=complete, unavailable=why.get(relay))
            for relay, element, criterion in elements]


def csv_record(row: ComparisonRow) -> dict[str, object]:
    """A row as CSV fields: trip time in ms to 3 decimals (1 µs, finer than a sample), empty when none."""
    d = asdict(row)
    d["trip_time_ms"] = "" if row.trip_time_ms is None else f"{row.trip_time_ms:.3f}"
    return d


def row_from_csv(record: Mapping[str, str], case_id: str = "") -> ComparisonRow:
    """The inverse of csv_record (case_id given apart where a table has no such column); ValueError if malformed."""
    if record.get("tripped") not in ("True", "False"):
        raise ValueError(f"tripped must be True or False, got {record.get('tripped')!r}")
    time_ms = record["trip_time_ms"]
    return ComparisonRow(record.get("case_id", case_id), record["source"], record["fault_type"], float(record["m_f"]),
                         float(record["r_f_ohm"]), float(record["inception_deg"]), record["relay"], record["element"],
                         record["criterion"], record["expected"], record["tripped"] == "True",
                         float(time_ms) if time_ms else None, record["verdict"], record.get("note") or "")


def write_rows(rows: Sequence[ComparisonRow], out_dir: Path, stem: str = "comparison") -> tuple[Path, Path]:
    """Write rows as CSV and JSON (overwriting); returns both paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out_dir / f"{stem}.csv", out_dir / f"{stem}.json"
    with csv_path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow(csv_record(row))
    write_json(json_path, [asdict(r) for r in rows])
    return csv_path, json_path


def write_json(path: Path, data: object) -> None:
    """Write atomically (a reader never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def format_table(rows: Iterable[ComparisonRow]) -> str:
    header = ("case", "relay", "element", "crit.", "expected", "tripped", "t_trip ms", "verdict")
    body = [(r.case_id, r.relay, r.element, r.criterion or "-", r.expected, "yes" if r.tripped else "no",
             "-" if r.trip_time_ms is None else f"{r.trip_time_ms:.1f}", r.verdict) for r in rows]
    widths = [max(len(h), *(len(b[k]) for b in body)) if body else len(h) for k, h in enumerate(header)]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(header), line(tuple("-" * w for w in widths)), *(line(b) for b in body)])


def summarise(rows: Iterable[ComparisonRow]) -> dict[tuple[str, str, str], dict[str, float]]:
    """Per (relay, element, criterion): dependability and security in percent, mean trip time.

    Dependability = correct trips / internal cases; security = correct
    restraints / cases that must not trip (external and no-fault).
    """
    groups: dict[tuple[str, str, str], list[ComparisonRow]] = {}
    for r in rows:
        groups.setdefault((r.relay, r.element, r.criterion), []).append(r)
    out = {}
    for key, rs in groups.items():
        internal = [r for r in rs if r.expected == "internal"]
        restrain = [r for r in rs if r.expected in ("external", "no fault")]
        times = [r.trip_time_ms for r in internal if r.tripped and r.trip_time_ms is not None]
        out[key] = {
            "cases": len(rs),
            "dependability_pct": 100.0 * sum(r.tripped for r in internal) / len(internal) if internal else math.nan,
            "security_pct": 100.0 * sum(not r.tripped for r in restrain) / len(restrain) if restrain else math.nan,
            "mean_trip_time_ms": sum(times) / len(times) if times else math.nan,
        }
    return out
