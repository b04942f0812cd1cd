"""Replay of a recorded run through the relays over real DDS: the same decisions, also from a damaged bag."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from _procs import run_on_own_domain

from iq_relay.bag import decode_message, read_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TRIPS = "/relays/trips"


def trips(bag: Path) -> list[tuple]:
    out = []
    for r in read_bag(bag, on_damage=lambda exc: None):
        if r.topic == TRIPS:
            t = decode_message(r)
            out.append((t.relay_id, t.element, t.criterion, t.sample, tuple(t.loops), t.operate))
    return sorted(out)


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    return run_on_own_domain([sys.executable, "-m", *argv])


@pytest.fixture(scope="module")
def live_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("live")
    done = run("iq_relay.graph", "--out", str(out), "--open-loop", "--source", "GFM1", "--mf", "0.45", "--rf", "2",
               "--duration", "0.4")
    assert done.returncode == 0, done.stderr[-3000:]
    assert trips(out / "bag"), "the live run should trip (an internal fault)"
    return out / "bag"


@pytest.mark.parametrize("pacing", [["--max"], ["--realtime", "--rate", "4"]], ids=["max", "realtime-x4"])
def test_replay_reproduces_the_live_decisions(live_bag: Path, tmp_path: Path, pacing: list[str]) -> None:
    done = run("iq_relay.replay", str(live_bag), *pacing, "--record", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    assert trips(tmp_path / "bag") == trips(live_bag)


def test_truncated_bag_is_replayed_up_to_the_break_with_a_clear_message(live_bag: Path, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    mcap = next(live_bag.glob("*.mcap"))
    data = mcap.read_bytes()
    (damaged / mcap.name).write_bytes(data[: int(len(data) * 0.6)])
    done = run("iq_relay.replay", str(damaged / mcap.name), "--record", "--out", str(tmp_path / "out"))
    assert done.returncode == 3, done.stderr[-3000:]
    assert "truncated" in (done.stdout + done.stderr)
    replayed = trips(tmp_path / "out" / "bag")
    live = trips(live_bag)
    # What was replayed decided exactly as live, up to where the recording breaks.
    last_sample = max((t[3] for t in replayed), default=-1)
    assert replayed == [t for t in live if t[3] <= last_sample]


def test_a_bad_path_gets_a_clear_message_and_a_non_zero_exit(tmp_path: Path) -> None:
    done = run("iq_relay.replay", str(tmp_path / "no_such.mcap"))
    assert done.returncode == 1 and "no such file" in done.stderr
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all" * 10)
    done = run("iq_relay.replay", str(garbage), "--out", str(tmp_path / "o"))
    assert done.returncode != 0 and "MCAP" in (done.stdout + done.stderr)
    done = run("iq_relay.replay", "--frobnicate", str(garbage))
    assert done.returncode == 2 and "unrecognized arguments" in done.stderr
