"""The lab's GOOSE control blocks for relay trips: names, APPIDs and data set entries, shared by both ends.

The relay side (iq_relay goose_publisher) publishes one control block per relay; the plant side (grid_sim's
breaker) subscribes to those of the relays it accepts. Both build the block from the relay id and its
elements here, so the names and the data set agree without an SCL file:

- logical device `IQ<relay_id>` (IEC 61850-7-2 object names: letters, digits and underscores; the LD
  name at most 64 characters), control block `IQ<relay_id>/LLN0$GO$gcbTrip`, data set
  `IQ<relay_id>/LLN0$dsTrip`, goID the relay id;
- APPID 0x0100 + the relay's index in the run's list (IEC 61850-8-1 GOOSE range 0x0000-0x3FFF);
- data set entries, in order: `<element>.general`, `.phsA`, `.phsB`, `.phsC` (BOOLEAN) for each element,
  then `health` (INT, ENS Health: 1 Ok, 2 Warning, 3 Alarm).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["TripBlock", "trip_block", "parse_blocks", "block_entry", "data_set_entries", "HEALTH_OK", "HEALTH_WARNING", "HEALTH_ALARM",
           "APP_ID_BASE"]

HEALTH_OK, HEALTH_WARNING, HEALTH_ALARM = 1, 2, 3  # IEC 61850-7-3 ENS Health
APP_ID_BASE = 0x0100
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,61}$")  # "IQ" + this: an LD name of at most 64 characters


def data_set_entries(elements: Sequence[str]) -> tuple[str, ...]:
    return tuple(f"{e}.{leaf}" for e in elements for leaf in ("general", "phsA", "phsB", "phsC")) + ("health",)


@dataclass(frozen=True)
class TripBlock:
    relay_id: str
    gocb_ref: str
    dat_set: str
    go_id: str
    app_id: int
    elements: tuple[str, ...]

    @property
    def entries(self) -> tuple[str, ...]:
        return data_set_entries(self.elements)


def trip_block(relay_id: str, elements: Sequence[str], index: int) -> TripBlock:
    """The control block of relay `relay_id` (elements in the order of its data set), `index` its place in
    the run's list of relays."""
    if not _NAME.match(relay_id):
        raise ValueError(f"relay id {relay_id!r} cannot name a logical device (letters, digits, underscores, "
                         "starting with a letter, at most 62 characters)")
    if not elements:
        raise ValueError(f"relay {relay_id}: a trip data set needs at least one element")
    if not 0 <= index <= 0x3FFF - APP_ID_BASE:
        raise ValueError(f"relay index {index} gives no GOOSE APPID")
    ld = f"IQ{relay_id}"
    return TripBlock(relay_id, f"{ld}/LLN0$GO$gcbTrip", f"{ld}/LLN0$dsTrip", relay_id, APP_ID_BASE + index,
                     tuple(elements))


def block_entry(relay_id: str, elements: Sequence[str]) -> str:
    """The `RELAY_ID:ELEMENT,ELEMENT` text of a relay's block, as the nodes' parameters take it."""
    return f"{relay_id}:{','.join(elements)}"


def parse_blocks(entries: Sequence[str]) -> list[TripBlock]:
    """`RELAY_ID:ELEMENT,ELEMENT` entries, in the run's order -> their control blocks (ValueError naming a bad
    entry). The relay side (goose_publisher) and the breaker (grid_sim) take the same list."""
    blocks: list[TripBlock] = []
    for entry in (e for e in entries if e):
        relay_id, sep, elements = entry.partition(":")
        if not sep or not elements:
            raise ValueError(f"GOOSE block {entry!r}: give RELAY_ID:ELEMENT[,ELEMENT...]")
        blocks.append(trip_block(relay_id, tuple(e for e in elements.split(",") if e), len(blocks)))
    return blocks
