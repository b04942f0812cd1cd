"""The few BER rules (ITU-T X.690) that 9-2 SV and 8-1 GOOSE PDUs use: one-octet tags, definite lengths,
INTEGER, BOOLEAN, VisibleString, and the IEC 61850 UtcTime.

Reading is bounds-checked at every step against the end of the enclosing element: a length that runs
past it, a multi-octet tag (no tag of either PDU needs one), the indefinite length form (not used by
IEC 61850) or a length of more than four octets is refused with the caller's error class and a one-line
reason. Nothing here can raise IndexError or struct.error on any input.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000
_FRACTION = 1 << 24  # UtcTime's fraction of a second is a 24-bit binary fraction (IEC 61850-8-1, 8.1.3.7)


def encode_length(n: int) -> bytes:
    """Definite length, short form below 128, else the long form in as few octets as it needs."""
    if n < 0x80:
        return bytes((n,))
    body = n.to_bytes((n.bit_length() + 7) // 8, "big")
    return bytes((0x80 | len(body),)) + body


def tlv(tag: int, content: bytes) -> bytes:
    return bytes((tag,)) + encode_length(len(content)) + content


def encode_signed(n: int) -> bytes:
    """INTEGER content octets: minimal two's complement (X.690 8.3.2)."""
    return n.to_bytes(max(1, (n + (n < 0)).bit_length() // 8 + 1), "big", signed=True)


def encode_unsigned(n: int) -> bytes:
    """An unsigned value as INTEGER content: minimal, with a leading zero octet where the top bit is set."""
    if n < 0:
        raise ValueError(f"{n} is negative")
    return encode_signed(n)


def read_tlv(buf: bytes, pos: int, end: int, error: type[Exception], what: str) -> tuple[int, int, int]:
    """(tag, start, stop) of the element at pos, which must lie wholly before end."""
    if pos + 2 > end:
        raise error(f"truncated at {what}: {end - pos} bytes left, a tag and a length need 2")
    tag = buf[pos]
    if tag & 0x1F == 0x1F:
        raise error(f"bad tag 0x{tag:02x} at {what} (multi-octet tags are not used by IEC 61850)")
    first = buf[pos + 1]
    start = pos + 2
    if first < 0x80:
        length = first
    elif first == 0x80:
        raise error(f"indefinite length at {what} (tag 0x{tag:02x}); IEC 61850 uses definite lengths only")
    else:
        k = first & 0x7F
        if k > 4:
            raise error(f"length of {k} octets at {what} (tag 0x{tag:02x}); at most 4 are meaningful")
        if start + k > end:
            raise error(f"truncated in the length of {what} (tag 0x{tag:02x})")
        length = int.from_bytes(buf[start:start + k], "big")
        start += k
    if start + length > end:
        raise error(f"length {length} of {what} (tag 0x{tag:02x}) runs {start + length - end} bytes past "
                    f"the end of its enclosing element")
    return tag, start, start + length


def expect(buf: bytes, pos: int, end: int, tag: int, error: type[Exception], what: str) -> tuple[int, int]:
    """(start, stop) of the element at pos, which must carry tag."""
    got, start, stop = read_tlv(buf, pos, end, error, what)
    if got != tag:
        raise error(f"bad tag 0x{got:02x} where {what} (0x{tag:02x}) belongs")
    return start, stop


def decode_signed(content: bytes, error: type[Exception], what: str, max_octets: int = 8) -> int:
    if not 1 <= len(content) <= max_octets:
        raise error(f"{what} is an INTEGER of {len(content)} octets (1 to {max_octets} allowed)")
    return int.from_bytes(content, "big", signed=True)


def decode_unsigned(content: bytes, error: type[Exception], what: str, bits: int = 32) -> int:
    """A non-negative INTEGER of at most `bits` bits (a leading zero octet allowed, non-minimal forms read)."""
    value = decode_signed(content, error, what, max_octets=bits // 8 + 1)
    if not 0 <= value < 1 << bits:
        raise error(f"{what} = {value} is out of range for an unsigned {bits}-bit value")
    return value


def decode_boolean(content: bytes, error: type[Exception], what: str) -> bool:
    if len(content) != 1:
        raise error(f"{what} is a BOOLEAN of {len(content)} octets (1 expected)")
    return content[0] != 0


def is_visible(text: str) -> bool:
    """VisibleString (ISO 646 graphic characters and space, 0x20 to 0x7E)."""
    return all(" " <= c <= "~" for c in text)


def decode_visible(content: bytes, error: type[Exception], what: str) -> str:
    if any(not 0x20 <= b <= 0x7E for b in content):
        raise error(f"{what} is not a VisibleString (a byte outside 0x20..0x7E)")
    return content.decode("ascii")


def encode_utc_time(t_ns: int, quality: int) -> bytes:
    """UtcTime: seconds since 1970-01-01 (4 octets), fraction of the second (3 octets, rounded to
    nearest), time quality (1 octet)."""
    sec, ns = divmod(t_ns, NS_PER_S)
    fraction = (ns * _FRACTION + NS_PER_S // 2) // NS_PER_S
    if fraction == _FRACTION:  # rounded up into the next second
        sec, fraction = sec + 1, 0
    if not 0 <= sec < 1 << 32:
        raise ValueError(f"time {t_ns} ns is outside the UtcTime range (1970 to 2106)")
    return sec.to_bytes(4, "big") + fraction.to_bytes(3, "big") + bytes((quality & 0xFF,))


def decode_utc_time(content: bytes, error: type[Exception], what: str) -> tuple[int, int]:
    """(t_ns rounded to the nearest ns, time quality octet)."""
    if len(content) != 8:
        raise error(f"{what} is a UtcTime of {len(content)} octets (8 expected)")
    sec = int.from_bytes(content[0:4], "big")
    fraction = int.from_bytes(content[4:7], "big")
    return sec * NS_PER_S + (fraction * NS_PER_S + _FRACTION // 2) // _FRACTION, content[7]
