"""The Ethernet frame around an SV or GOOSE APDU (IEC 61850-9-2 5.3.3 / 8-1 Annex C, IEEE 802.1Q).

    destination (6) | source (6) | [0x8100, PCP (3 bits) DEI (1) VID (12)] | EtherType (2)
    | APPID (2) | Length (2) | Reserved1 (2) | Reserved2 (2) | APDU

Length counts from APPID to the end of the APDU (8 + the APDU). Edition 2 gives Reserved1's most
significant bit (bit 15) to the Simulate flag. Bytes after the end the Length field gives are refused
(an oversized frame): the smallest valid SV or GOOSE frame is longer than Ethernet's 60-byte minimum, so
none arrives padded, and a capture that keeps the FCS is not what a receiver sees.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

ETHERTYPE_VLAN = 0x8100
ETHERTYPE_GOOSE = 0x88B8
ETHERTYPE_SV = 0x88BA
MAX_FRAME = 1522  # bytes, an 802.1Q-tagged frame with its FCS (IEEE 802.3 maxFrameSize)
SIMULATE_BIT = 0x8000  # of Reserved1, IEC 61850-8-1/9-2 Ed.2

_HEADER = struct.Struct(">HHHH")  # APPID, Length, Reserved1, Reserved2


def mac_bytes(text: str, what: str, error: type[Exception]) -> bytes:
    """'01:0C:CD:04:00:01' (or with '-') as 6 bytes."""
    parts = text.replace("-", ":").split(":") if isinstance(text, str) else []
    try:
        if len(parts) != 6 or any(len(p) != 2 for p in parts):
            raise ValueError
        return bytes(int(p, 16) for p in parts)
    except ValueError:
        raise error(f"{what} {text!r} is not a MAC address (six hex octets, e.g. 01:0C:CD:04:00:01)") from None


def mac_text(raw: bytes) -> str:
    return raw.hex(":")


def header(dst: bytes, src: bytes, vlan_id: int | None, vlan_priority: int, ethertype: int, app_id: int,
           apdu_length: int) -> bytes:
    """Everything before the APDU (Reserved1 zero: the Simulate bit is patched per frame)."""
    tag = b"" if vlan_id is None else struct.pack(">HH", ETHERTYPE_VLAN, (vlan_priority << 13) | vlan_id)
    return dst + src + tag + struct.pack(">H", ethertype) + _HEADER.pack(app_id, 8 + apdu_length, 0, 0)


class Link(NamedTuple):
    """The link-layer fields of a frame and where its APDU lies."""

    dst: str
    src: str
    vlan: tuple[int, int] | None  # (VID, priority)
    app_id: int
    reserved1: int
    reserved2: int
    apdu_start: int
    apdu_end: int


def parse_link(buf: bytes, ethertype: int, name: str, error: type[Exception]) -> Link:
    size = len(buf)
    if size > MAX_FRAME:
        raise error(f"oversized: {size} bytes, more than an Ethernet frame's {MAX_FRAME}")
    if size < 14:
        raise error(f"truncated: {size} bytes, shorter than an Ethernet header")
    pos = 12
    vlan = None
    got = (buf[12] << 8) | buf[13]
    if got == ETHERTYPE_VLAN:
        if size < 18:
            raise error(f"truncated in the 802.1Q tag: {size} bytes")
        tci = (buf[14] << 8) | buf[15]
        vlan = (tci & 0x0FFF, tci >> 13)
        pos = 16
        got = (buf[16] << 8) | buf[17]
    if got != ethertype:
        raise error(f"wrong EtherType 0x{got:04x}: {name} is 0x{ethertype:04x}")
    pos += 2
    if size < pos + 8:
        raise error(f"truncated: {size} bytes, the {name} header (APPID, Length, Reserved1/2) ends at {pos + 8}")
    app_id, length, reserved1, reserved2 = _HEADER.unpack_from(buf, pos)
    if length < 8:
        raise error(f"Length field {length} is less than the 8 bytes of the {name} header")
    end = pos + length
    if end > size:
        raise error(f"truncated: the Length field says {length} bytes from APPID, the frame has {size - pos}")
    if end < size:
        raise error(f"oversized: {size - end} bytes after the end its Length field ({length}) gives")
    return Link(mac_text(buf[0:6]), mac_text(buf[6:12]), vlan, app_id, reserved1, reserved2, pos + 8, end)
