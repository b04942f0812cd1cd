"""Damaged bags, generated: reading always ends, fails only as a BagError, and never finds more than was written.

The bag is a run of a few hundred messages in chunks of 1 KiB (so that damage
hits every kind of record: header, schemas, channels, chunks, message indexes,
summary, footer); hypothesis flips bytes, cuts the file, inserts and removes
byte ranges. Read through the paths replay and the COMTRADE export use
(`bag_items`, `read_bag`/`load_bag`), and a few damaged bags through the
replay command itself.
"""

from __future__ import annotations

import random
import re
import struct
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _procs import run_on_own_domain
from iq_common import topics
from iq_relay.bag import BagError, BagLayoutError, BagRecord, CorruptBagError, load_bag, read_bag
from iq_relay.nodes.replay import bag_items
from test_bag import write_run

READ_LIMIT_S = 5.0  # a damaged file of 100 kB reads in milliseconds; a hang or a quadratic scan would not
RECOVERED = re.compile(r"(\d+) messages recovered")


@dataclass(frozen=True)
class SmallBag:
    """The bytes of a good bag, what was written to it, and a directory to put damaged copies in."""

    data: bytes = field(repr=False)  # hypothesis prints the arguments of a failing case: not 80 kB of them
    written: list[BagRecord] = field(repr=False)
    root: Path


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> SmallBag:
    root = tmp_path_factory.mktemp("fuzz")
    written = write_run(root / "good", chunk_size=1024)
    return SmallBag((root / "good" / "good_0.mcap").read_bytes(), written, root)


# Where damage goes: near the start (magic, header, schemas, channels), near the end (summary,
# footer, closing magic), or anywhere (a fraction of the length).
_WHERE = st.one_of(st.tuples(st.just("start"), st.integers(0, 400)),
                   st.tuples(st.just("end"), st.integers(1, 600)),
                   st.tuples(st.just("at"), st.floats(0.0, 1.0)))
_DAMAGE = st.one_of(
    st.tuples(st.just("flip"), _WHERE, st.integers(1, 255)),
    st.tuples(st.just("cut"), _WHERE),
    st.tuples(st.just("insert"), _WHERE, st.binary(min_size=1, max_size=80)),
    st.tuples(st.just("remove"), _WHERE, st.integers(1, 600)),
)


def _position(where: tuple[str, float], size: int) -> int:
    kind, value = where
    at = int(value) if kind == "start" else size - int(value) if kind == "end" else int(value * size)
    return min(max(at, 0), max(size - 1, 0))


def damaged(data: bytes, damages: list[tuple]) -> bytes:
    out = bytearray(data)
    for kind, where, *arg in damages:
        at = _position(where, len(out))
        if kind == "flip" and out:
            out[at] ^= arg[0]
        elif kind == "cut":
            del out[at:]
        elif kind == "insert":
            out[at:at] = arg[0]
        elif kind == "remove":
            del out[at:at + arg[0]]
    return bytes(out)


def _timed(what: str, read):
    start = time.monotonic()
    try:
        return read()
    except BagError:  # the one kind of failure allowed; anything else fails the test with its traceback
        return None
    finally:
        assert time.monotonic() - start < READ_LIMIT_S, f"{what} took {time.monotonic() - start:.1f} s"


@settings(max_examples=250, deadline=None)
@given(st.lists(_DAMAGE, min_size=1, max_size=4))
def test_damaged_bags_read_to_an_end_with_only_bag_errors_and_never_more_than_was_written(
        small_bag: SmallBag, damages: list[tuple]) -> None:
    good, written, root = small_bag.data, small_bag.written, small_bag.root
    path = root / "damaged.mcap"
    path.write_bytes(damaged(good, damages))

    report = _timed("load_bag", lambda: load_bag(path))
    if report is not None:
        assert len(report.records) <= len(written)
        for problem in report.problems:
            assert isinstance(problem, CorruptBagError) and not isinstance(problem, BagLayoutError)
            # The count is what the file gave, all of it: the same number the records show.
            assert problem.recovered_messages == len(report.records) <= len(written)
        notices: list[CorruptBagError] = []
        streamed = _timed("read_bag", lambda: list(read_bag(path, on_damage=notices.append)))
        assert streamed == report.records and [str(n) for n in notices] == [str(p) for p in report.problems]

    # Replay's reading: the sampled values and fault events, each recovered count within what was written.
    damage: list[str] = []
    items = _timed("bag_items", lambda: list(bag_items(path, damage)))
    if items is not None:
        assert len(items) <= sum(r.topic in (topics.SAMPLED_VALUES, topics.FAULT_EVENTS) for r in written)
        assert all(int(n) <= len(written) for note in damage for n in RECOVERED.findall(note))


def test_every_bit_flip_in_the_header_and_the_first_schema_record_costs_no_message(small_bag: SmallBag) -> None:
    # Exhaustive where hypothesis samples: each bit of the Header record (bytes 8..59) and of the head and
    # first fields of the schema after it. Each is damage to name, never a truncation, and the chunks,
    # which carry their own copies of the schemas and channels, still give every message.
    good, written, root = small_bag.data, small_bag.written, small_bag.root
    path = root / "flipped.mcap"
    for at in range(8, 100):
        for bit in range(8):
            data = bytearray(good)
            data[at] ^= 1 << bit
            path.write_bytes(bytes(data))
            report = load_bag(path)
            assert report.records == sorted(written, key=lambda r: r.log_time_ns), (at, bit, report.problems)
            assert all("truncated" not in str(p) for p in report.problems), (at, bit, report.problems)


def _top_level(data: bytes) -> list[tuple[int, int]]:
    """(position, opcode) of each record of a good file, from the Header on."""
    out, pos = [], 8
    while pos < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, opcode))
        pos += 9 + length
    return out


def _misleading_header(good: bytes, put: Callable[[bytearray, int], None]) -> bytes:
    """The Header's profile length (bytes 17..20) pointed into the first MessageIndex record's entries (which
    no reading needs), where `put(data, X)` writes the library length that ends the fields at a place of its
    choice; the Header's length field is intact."""
    index = next(pos for pos, opcode in _top_level(good) if opcode == 0x07)
    x = index + 9 + 2 + 4  # channel id, then the entries' byte length: X is in the first entry
    data = bytearray(good)
    struct.pack_into("<I", data, 17, x - 21)
    put(data, x)
    return bytes(data)


def _lone_record(data: bytearray, x: int, chunks: list[int]) -> None:
    # The fields end at a private record of 1 byte, followed by no record (the CI failure behind this: a
    # flipped profile length pointed at message padding that read as one record, and the reader read on
    # from there, losing 25 of 402 messages).
    struct.pack_into("<IBQB", data, x, 0, 0x80, 1, 0xFF)  # library length 0, then opcode 0x80, 1 byte


def _a_later_chunk(data: bytearray, x: int, chunks: list[int]) -> None:
    # The fields end where a chunk starts, a run of whole records as long as the true one after the
    # Header: the nearer start loses nothing, the other would lose what lies between.
    target = next(c for c in chunks if c > x + 4)
    struct.pack_into("<I", data, x, target - (x + 4))


@pytest.mark.parametrize("put", [_lone_record, _a_later_chunk])
def test_a_header_whose_fields_point_elsewhere_is_read_on_from_its_length_with_no_message_lost(
        small_bag: SmallBag, put: Callable[[bytearray, int, list[int]], None]) -> None:
    chunks = [pos for pos, opcode in _top_level(small_bag.data) if opcode == 0x06]
    path = small_bag.root / "misleading.mcap"
    path.write_bytes(_misleading_header(small_bag.data, lambda data, x: put(data, x, chunks)))
    report = load_bag(path)
    assert report.records == sorted(small_bag.written, key=lambda r: r.log_time_ns)
    (problem,) = report.problems
    assert "Header record at byte 8" in problem.detail and "skipped it" in problem.detail


# End to end: the replay command on damaged bags, each run on a ROS domain of its own (a few at once).

def _replay(bag: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    done = run_on_own_domain([sys.executable, "-m", "iq_relay.replay", str(bag), "--out", str(out), *extra],
                             timeout_s=120.0)
    return done.returncode, done.stdout, done.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_the_replay_command_on_damaged_bags_exits_0_1_or_3_with_a_message_and_no_traceback(
        small_bag: SmallBag, tmp_path: Path) -> None:
    from test_replay import _sv_bag

    n_batches = 200
    _sv_bag(tmp_path / "sv", [(5 * k, 5, 0) for k in range(n_batches)])
    good = (tmp_path / "sv" / "sv_0.mcap").read_bytes()
    header_flip = bytearray(good)
    header_flip[9] ^= 0xFF  # issue 13: read as "truncated", 0 messages, from an otherwise intact file
    rng = random.Random(13)
    several = damaged(good, [("flip", ("at", rng.random()), rng.randrange(1, 256)) for _ in range(6)]
                      + [("remove", ("at", 0.6), 300), ("insert", ("at", 0.3), rng.randbytes(40)),
                         ("cut", ("end", 700))])
    bags = {"header_flip": bytes(header_flip), "several": several, "empty": b""}
    for name, data in bags.items():
        (tmp_path / f"{name}.mcap").write_bytes(data)
    # An unreadable bag ends the replay before its other nodes are up: one process (--single-process),
    # so that none is stopped halfway through its imports.
    runs = {"header_flip": (), "several": (), "empty": ("--single-process",)}
    with ThreadPoolExecutor(len(runs)) as pool:
        done = dict(zip(runs, pool.map(lambda name: _replay(tmp_path / f"{name}.mcap", tmp_path / f"out_{name}",
                                                                 *runs[name]), runs)))
    for name, (code, out, err) in done.items():
        assert code in (0, 1, 3), (name, code, err[-3000:])
        assert "Traceback" not in err, (name, err[-3000:])
        assert all(int(n) <= n_batches for n in RECOVERED.findall(out + err)), (name, out)
    code, out, err = done["header_flip"]
    assert code == 3 and "damaged Header record at byte 8" in err and "truncated" not in out + err
    assert f'"replayed_batches": {n_batches}' in out  # every batch of the otherwise intact file
    code, out, err = done["several"]
    assert code == 3 and "messages recovered" in out + err
    code, out, err = done["empty"]
    assert code == 1 and "empty file" in err  # as a file that is not MCAP at all, not a damaged bag (3)
