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
                conf_rev=1, nds_com=False, num_entries=len(values), values=tuple(values), t_quality=0x8A)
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
    (dict(t_ns=NOW - 105_000_000), "expired", "ran out: the state is 105.0 ms old"),
    (dict(tal_ms=0), "expired", "timeAllowedToLive 0 ms"),
], ids=["gocbRef", "appID", "dataset", "confRev", "test", "stale", "no-TAL"])
def test_an_invalid_trip_message_is_ignored_with_its_reason(change, kind, says) -> None:
    listener = GooseTripListener([SUB])
    v = listener.receive(_msg(ZONE1_TRIP, **change), NOW)
    assert not v.trip and says in v.reason and listener.ignored == {kind: 1}


def test_the_age_of_t_is_judged_only_from_a_synchronised_clock() -> None:
    # A publisher that has no time yet says so (ClockNotSynchronized): its t of 0 is no age.
    assert GooseTripListener([SUB]).receive(_msg(ZONE1_TRIP, t_ns=0, t_quality=0xAA), NOW).trip
    assert not GooseTripListener([SUB]).receive(_msg(ZONE1_TRIP, t_ns=0, t_quality=0x8A), NOW).trip


def test_a_repeat_long_after_its_states_change_is_alive() -> None:
    # t is the time of the change: the heartbeat repeats a state minutes later, with a fresh TAL.
    listener = GooseTripListener([SUB])
    assert listener.receive(_msg(ZONE1_TRIP, st_num=3, sq_num=40, t_ns=NOW - 60 * 10**9, tal_ms=2000), NOW).trip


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


# --- the relay's side: GooseState (iq_relay.goose_out) and the whole chain over the codec ----------------------

def _state():
    from iq_common.iec61850.goose import RetransmitSchedule
    from iq_relay.goose_out import GooseState

    return GooseState(("quad.zone1", "quad.zone2"), RetransmitSchedule(first_ms=2.0, heartbeat_ms=1000.0))


def test_a_change_is_sent_at_once_with_a_new_st_num_then_repeated_at_growing_intervals() -> None:
    state = _state()
    first = state.first(NOW)
    assert (first.st_num, first.sq_num, first.values) == (1, 0, (False,) * 8 + (1,))
    trip = state.set_trip("quad.zone1", True, ["AB"], NOW + 10**6)
    assert (trip.st_num, trip.sq_num, trip.t_ns) == (2, 0, NOW + 10**6)
    assert trip.values == (True, True, True, False) + (False,) * 4 + (1,) and trip.tal_ms == 4.0
    assert state.set_trip("quad.zone1", True, ["AB"], NOW + 2 * 10**6) is None  # no change, nothing new
    sent, t = [], NOW + 10**6
    while len(sent) < 12:
        t += 100_000  # a 0.1 ms timer
        repeat = state.repeat_if_due(t)
        if repeat is not None:
            sent.append((t, repeat))
    gaps_ms = [round((b[0] - a[0]) / 1e6, 1) for a, b in zip([(NOW + 10**6, trip)] + sent, sent)]
    assert gaps_ms == [2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0, 1000.0, 1000.0, 1000.0]
    assert [r.sq_num for _, r in sent] == list(range(1, 13)) and {r.st_num for _, r in sent} == {2}
    assert [r.tal_ms for _, r in sent][:3] == [8.0, 16.0, 32.0] and sent[-1][1].tal_ms == 2000.0
    reset = state.set_trip("quad.zone1", False, [], t)
    assert (reset.st_num, reset.sq_num, reset.values[:4]) == (3, 0, (False,) * 4)
    assert state.set_health(2, t).st_num == 4 and state.set_health(2, t) is None
    with pytest.raises(KeyError):
        state.set_trip("td21.zone1", True, ["AG"], t)


def test_a_trip_goes_from_the_relays_state_over_the_wire_format_to_the_breaker() -> None:
    from iq_common.iec61850.goose import GooseConfig, GooseEncoder, decode_goose
    from iq_common.iec61850.trip_blocks import trip_block

    block = trip_block("quad", ("quad.zone1", "quad.zone2"), 1)
    sub = GooseSubscription(block.relay_id, block.gocb_ref, block.app_id, block.dat_set, block.entries)
    enc = GooseEncoder(GooseConfig(gocb_ref=block.gocb_ref, dat_set=block.dat_set, src_mac="02:00:00:00:00:02",
                                   go_id=block.go_id, app_id=block.app_id))
    listener = GooseTripListener([sub])
    state = _state()
    for send, expect in ((state.first(NOW), False), (state.set_trip("quad.zone1", True, ["CG"], NOW + 10**6), True)):
        msg = decode_goose(enc.encode(send.st_num, send.sq_num, send.t_ns, send.tal_ms, list(send.values)))
        assert listener.receive(msg, send.t_ns + 300_000).trip is expect
    test_state = _state()
    send = test_state.set_trip("quad.zone1", True, ["CG"], NOW)
    msg = decode_goose(enc.encode(send.st_num + 10, 0, send.t_ns, send.tal_ms, list(send.values), test=True))
    assert not listener.receive(msg, NOW).trip
