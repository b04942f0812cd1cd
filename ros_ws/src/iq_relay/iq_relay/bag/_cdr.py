"""What the bag needs to know of serialized (CDR) messages without deserializing them."""

from __future__ import annotations

import struct

__all__ = ["header_stamp_ns"]

NS_PER_S = 1_000_000_000

# The 4-byte encapsulation header names the byte order; the Header's stamp (int32 sec, uint32 nanosec)
# is the first thing after it in plain CDR and in PLAIN_CDR2 alike (no DHEADER before a final type).
_BYTE_ORDER = {b"\x00\x00": ">", b"\x00\x01": "<", b"\x00\x06": ">", b"\x00\x07": "<"}


def header_stamp_ns(data: bytes) -> int | None:
    """The std_msgs/Header stamp of a serialized message whose first field is a Header, in ns; None if unreadable."""
    order = _BYTE_ORDER.get(bytes(data[:2]))
    if order is None or len(data) < 12:
        return None
    sec, nanosec = struct.unpack_from(f"{order}iI", data, 4)
    return int(sec) * NS_PER_S + int(nanosec)
