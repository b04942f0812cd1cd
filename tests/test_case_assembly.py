"""One case assembler (iq_relay.comparison.case_info / assemble_case) for the comparison logger and the sweep.

The logger assembles a case from what it heard, the sweep from what it simulated; for the same case,
trips and ends they give the same rows (issue 14.4d).
"""

from __future__ import annotations

import pytest

from iq_relay.comparison import CaseInfo, ComparisonRow, Zone, assemble_case, case_info, judge
from iq_relay.kinds import default_zone

FS = 5000.0


def test_the_fault_lasts_to_the_first_pole_opening_or_else_to_the_end_of_the_case() -> None:
    args = ("k", "SG", "ABCG", 0.5, 0.0, 0.0, FS)
    assert case_info(*args, 1000, cleared_sample=1500, end_sample=3000).fault_duration_s == pytest.approx(0.1)
    assert case_info(*args, 1000, end_sample=3000).fault_duration_s == pytest.approx(0.4)
    assert case_info(*args, 1000).fault_duration_s is None  # no end heard (yet)
    assert case_info(*args, None, end_sample=3000) == CaseInfo(*args, None, None)  # no fault


def test_rows_follow_the_elements_given_each_judged_with_its_trip_and_its_relays_availability() -> None:
    info = case_info("k", "SG", "ABCG", 0.5, 0.0, 0.0, FS, 1000, end_sample=3000)
    elements = [("q", "quad.zone2", ""), ("t", "td21.zone1", "time"), ("q", "quad.zone1", "")]
    trips = {("t", "td21.zone1", "time"): 1020, ("q", "quad.zone1", ""): 1100, ("t", "td21.zone1", "threshold"): 5}
    rows = assemble_case(info, elements, trips, unavailable={"q": ("outage", "gone at 1200"), "t": None})
    assert [(r.relay, r.element) for r in rows] == [(r, e) for r, e, _ in elements]  # the caller's order
    assert rows == [judge(info, "q", "quad.zone2", "", None, unavailable=("outage", "gone at 1200")),
                    judge(info, "t", "td21.zone1", "time", 1020),
                    judge(info, "q", "quad.zone1", "", 1100, unavailable=("outage", "gone at 1200"))]
    assert [r.verdict for r in rows] == ["outage", "correct trip", "correct trip"]
    incomplete = assemble_case(info, elements, trips, complete=False, zones={("t", "td21.zone1", "time"): Zone(0.4, 0)})
    assert {r.verdict for r in incomplete} == {"incomplete"} and incomplete[1].expected == "external"


def test_each_element_is_judged_against_its_own_zone_and_otherwise_its_kinds_default() -> None:
    info = case_info("k", "SG", "ABCG", 0.85, 0.0, 0.0, FS, 1000, end_sample=1000 + int(0.2 * FS))
    elements = [("t", "td21.zone1", "time"), ("q", "quad.zone1", ""), ("q", "quad.zone2", "")]
    by_default = assemble_case(info, elements, {})
    assert [r.expected for r in by_default] == ["external", "external", "not required"]  # 0.8, 0.8; 200 ms < 320 ms
    zones = {("t", "td21.zone1", "time"): Zone(0.9, 0.0), ("q", "quad.zone1", ""): Zone(0.9, 0.01),
             ("q", "quad.zone2", ""): Zone(1.2, 0.15)}
    assert [r.expected for r in assemble_case(info, elements, {}, zones=zones)] == ["internal"] * 3
    assert judge(info, "t", "td21.zone1", "time", None, zone=Zone(0.9, 0.0)).verdict == "missed trip"
    assert judge(info, "t", "td21.zone1", "time", None).verdict == "correct restraint"
    # The kinds' defaults are their settings' (iq_relay.kinds), not constants of the judgement.
    assert default_zone("quad.zone2") == Zone(1.2, 0.3) and default_zone("td21.zone1") == Zone(0.8, 0.0)
    assert default_zone("quad.zone1") == Zone(0.8, 0.01) and default_zone("nope") is None


def _as_heard(case, info: CaseInfo, rows: list[ComparisonRow], n_samples: int, tmp_path) -> list[ComparisonRow]:
    """The rows a comparison logger writes when it hears this case: its events, every relay armed
    throughout, and each row's trip at its deciding sample."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from iq_msgs.msg import FaultEvent, RelayState, Trip
    from iq_relay.launch import DEFAULT_RELAYS, expected_elements
    from iq_relay.nodes.logger import ComparisonLogger

    context = Context()
    rclpy.init(context=context)
    logger = ComparisonLogger(context=context, parameter_overrides=[
        Parameter("out_dir", value=str(tmp_path)), Parameter("exit_after_cases", value=0),
        Parameter("relays", value=expected_elements(DEFAULT_RELAYS))])
    try:
        event = dict(case_id=case.case_id, source_kind=case.source, fault_type=case.fault_type, m_f=case.m_f,
                     r_f_ohm=case.r_f_ohm, inception_deg=case.inception_deg, sample_rate_hz=info.sample_rate_hz)
        logger._on_event(FaultEvent(event=FaultEvent.EVENT_CASE_START, sample=0, **event))
        logger._on_event(FaultEvent(event=FaultEvent.EVENT_FAULT_INCEPTION, inception_sample=info.inception_sample,
                                    sample=info.inception_sample, **event))
        for relay in DEFAULT_RELAYS:
            for k in range(0, n_samples, 25):
                logger._on_state(RelayState(relay_id=relay.relay_id, sample=k, blocked=False))
        for r in rows:
            if r.tripped:
                sample = info.inception_sample + round(r.trip_time_ms * info.sample_rate_hz / 1e3)
                logger._on_trip(Trip(relay_id=r.relay, element=r.element, criterion=r.criterion, sample=sample,
                                     operate=True, loops=["AB"]))
        logger._on_event(FaultEvent(event=FaultEvent.EVENT_CASE_END, sample=n_samples, **event))
        logger.finish()
        return logger.rows
    finally:
        logger.destroy_node()
        rclpy.shutdown(context=context)


@pytest.mark.parametrize("m_f", [0.5, 0.9], ids=["internal", "external"])
def test_the_logger_and_the_sweep_assemble_the_same_rows_for_the_same_case(m_f: float, tmp_path) -> None:
    from dataclasses import asdict, fields

    from grid_sim.emt import simulate
    from iq_lab.sweep import SweepCase, _case_info, run_case

    case = SweepCase("SG", "ABCG", m_f, 0.0, 0.0)
    simulated = run_case(case).rows
    record = simulate(case.scenario())
    info = _case_info(case, record)
    assert info.fault_duration_s == pytest.approx((record.v.shape[0] - info.inception_sample) / record.sample_rate_hz)
    names = [f.name for f in fields(ComparisonRow)]
    key = lambda r: (r.relay, r.element, r.criterion)  # noqa: E731  (the logger's order is sorted, the sweep's the relays')
    swept = sorted((ComparisonRow(**{k: v for k, v in asdict(r).items() if k in names}) for r in simulated), key=key)
    # Not a vacuous check: zone 1 trips on the internal fault and restrains on the external one.
    assert ("correct trip" if m_f < 0.8 else "correct restraint") in {r.verdict for r in swept}
    heard = sorted(_as_heard(case, info, swept, record.v.shape[0], tmp_path), key=key)
    assert heard == swept


@pytest.mark.parametrize("reach, delay, expected", [([0.9], [0.0], "internal"), ([float("nan")], [0.0], "external"),
                                                    ([0.9, 0.9], [0.0], "external")],
                         ids=["stated", "nan-refused", "wrong-length-refused"])
def test_the_logger_judges_an_element_against_the_zone_its_relay_states(reach, delay, expected, tmp_path) -> None:
    """RelayState.reach_m / delay_s: a usable zone is what the element is judged against; a NaN or a list that
    does not match the elements is refused with a warning and the kind's default (0.8) is used."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from iq_msgs.msg import FaultEvent, RelayState
    from iq_relay.nodes.logger import ComparisonLogger

    context = Context()
    rclpy.init(context=context)
    logger = ComparisonLogger(context=context, parameter_overrides=[
        Parameter("out_dir", value=str(tmp_path)), Parameter("exit_after_cases", value=0)])
    try:
        event = dict(case_id="c", source_kind="SG", fault_type="ABCG", m_f=0.85, r_f_ohm=0.0, inception_deg=0.0,
                     sample_rate_hz=FS)
        logger._on_event(FaultEvent(event=FaultEvent.EVENT_CASE_START, sample=0, **event))
        logger._on_event(FaultEvent(event=FaultEvent.EVENT_FAULT_INCEPTION, inception_sample=500, sample=500, **event))
        for k in range(0, 2000, 25):
            logger._on_state(RelayState(relay_id="t", elements=["td21.zone1"], criterion="time", reach_m=reach,
                                        delay_s=delay, sample=k, blocked=False))
        logger._on_event(FaultEvent(event=FaultEvent.EVENT_CASE_END, sample=2000, **event))
        logger.finish()
        (row,) = logger.rows
        assert (row.relay, row.expected, row.verdict) == ("t", expected, "missed trip" if expected == "internal"
                                                           else "correct restraint")
        assert logger._bad_zones == (set() if expected == "internal" else {"t"})
    finally:
        logger.destroy_node()
        rclpy.shutdown(context=context)
