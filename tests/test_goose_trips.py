"""GOOSE trips into the simulated breaker (grid_sim.goose_in): what opens it and what is ignored, with why."""

from __future__ import annotations

from dataclasses import replace

import pytest

from grid_sim.goose_in import GooseSubscription, GooseTripListener
from iq_common.iec61850.goose import GooseMessage

ENTRIES = ("quad.zone1.general", "quad.zone1.phsA", "quad.zone1.phsB", "quad.zone1.phsC",
           "quad.zone2.general", "quad.zone2.phsA", "quad.zone2.phsB", "quad.zone2.phsC", "health")
SUB = GooseSubscription("quad", "IQRELAYquad/LLN0$GO$gcbTrip", 0x0101, "IQRELAYquad/LLN0$dsTrip", ENTRIES)
NOW = 1_765_000_000 * 10**9


def _msg(values=(False,) * 8 + (1,), **kw) -> GooseMessage:
    base = dict(dst="01:0c:cd:01:00:01", src="02:00:00:00:00:02", vlan=None, app_id=0x0101, gocb_ref=SUB.gocb_ref,
                tal_ms=4, dat_set=SUB.dat_set, go_id="quad", t_ns=NOW - 1_000_000, st_num=1, sq_num=0, test=False,
                conf_rev=1, nds_com=False, num_entries=len(values), values=tuple(values))
    return GooseMessage(**{**base, **kw})


ZONE1_TRIP = (True, True, True, False) + (False,) * 4 + (1,)
ZONE2_TRIP = (False,) * 4 + (True, True, False, False) + (1,)


def test_a_valid_zone1_trip_opens_and_a_zone2_or_no_trip_does_not() -> None:
    listener = GooseTripListener([SUB])
    assert not listener.receive(_msg(), NOW).trip
    v = listener.receive(_msg(ZONE1_TRIP, st_num=2), NOW)
    assert (v.trip, v.relay_id, v.elements, v.reason) == (True, "quad", ("quad.zone1",), "")
    assert not GooseTripListener([SUB]).receive(_msg(ZONE2_TRIP), NOW).trip  # zone 2 is not accepted


@pytest.mark.parametrize("change, kind, says", [
    (dict(gocb_ref="OTHER/LLN0$GO$gcb"), "not subscribed", "is not an accepted relay's control block"),
    (dict(app_id=0x0202), "not subscribed", "APPID 0x0202"),
    (dict(dat_set="IQRELAYquad/LLN0$dsOther"), "data set", "not the configured"),
    (dict(conf_rev=2), "data set", "confRev 2"),
    (dict(test=True), "test", "test (simulation) flag"),
    (dict(t_ns=NOW - 5_000_000), "expired", "ran out: the state is 5.0 ms old"),
    (dict(tal_ms=0), "expired", "timeAllowedToLive 0 ms"),
], ids=["gocbRef", "appID", "dataset", "confRev", "test", "stale", "no-TAL"])
def test_an_invalid_trip_message_is_ignored_with_its_reason(change, kind, says) -> None:
    listener = GooseTripListener([SUB])
    v = listener.receive(_msg(ZONE1_TRIP, **change), NOW)
    assert not v.trip and says in v.reason and listener.ignored == {kind: 1}


def test_a_data_set_with_other_entries_is_never_read() -> None:
    listener = GooseTripListener([SUB])
    v = listener.receive(_msg(ZONE1_TRIP[:-1]), NOW)  # one entry short
    assert not v.trip and "with 8 entries" in v.reason


def test_duplicates_and_older_st_nums_are_ignored_repeats_of_the_state_are_taken() -> None:
    listener = GooseTripListener([SUB])
    assert not listener.receive(_msg(st_num=5, sq_num=0), NOW).trip
    assert "again" in listener.receive(_msg(st_num=5, sq_num=0), NOW).reason  # the same message twice
    assert "older" in listener.receive(_msg(ZONE1_TRIP, st_num=4, sq_num=9), NOW).reason  # out of order
    # A repeat of a trip state whose first message was lost still trips (same stNum, next sqNum).
    listener = GooseTripListener([SUB])
    assert not listener.receive(_msg(st_num=7, sq_num=0), NOW).trip
    assert listener.receive(_msg(ZONE1_TRIP, st_num=8, sq_num=3), NOW).trip
    assert listener.ignored == {}


def test_st_num_newer_across_its_wrap() -> None:
    listener = GooseTripListener([SUB])
    listener.receive(_msg(st_num=2**32 - 1), NOW)
    assert listener.receive(_msg(ZONE1_TRIP, st_num=1), NOW).trip


def test_the_allowlist_is_per_relay() -> None:
    other = replace(SUB, relay_id="td21_time", gocb_ref="IQRELAYtd21_time/LLN0$GO$gcbTrip", app_id=0x0102)
    listener = GooseTripListener([other])
    assert "not an accepted" in listener.receive(_msg(ZONE1_TRIP), NOW).reason
