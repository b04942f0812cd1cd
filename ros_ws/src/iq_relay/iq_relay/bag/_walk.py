"""Walking the records of an MCAP file from its start, past damage, saying what each damage was.

mcap's StreamReader trusts every length field and reads each record by its
fields: one flipped byte in the Header record's length sends it into the
middle of the next record, everything after reads as garbage, and an intact
file came out as "truncated" with nothing recovered. Here a record's length
is checked against the size its own fields give. Where they disagree, the
one that a whole record follows wins (a damaged length field costs nothing);
where neither does, the walk resynchronises on the next whole record (its
fields fill its length exactly and a whole record or the file's end follows
it), so one damaged byte costs at most the record it is in. A walk always
moves forward and never reads a record twice: it ends, and it yields no
message more than the file holds.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import get_chunk_data_stream

__all__ = ["MAGIC", "Damage", "MessageTuple", "walk", "starts_like_mcap"]

MAGIC = b"\x89MCAP0\r\n"
# What decoding a chunk raises when it is damaged: bad records (mcap), CRC and UTF-8 mismatches
# (ValueError), undecompressible data (lz4 raises RuntimeError), short reads (struct, EOF).
_DAMAGE = (McapError, struct.error, ValueError, RuntimeError, EOFError)
# No real chunk decompresses to more: a damaged size field must not make zstd allocate gigabytes.
_MAX_UNCOMPRESSED = 4 << 30
# The spec lets a record grow new fields at its end, which older readers skip. No writer pads today;
# more than this is a damaged record (a flipped opcode that reads a chunk as a small record), never
# skipped in silence.
_MAX_PADDING = 64

_HEAD = struct.Struct("<BQ")  # opcode, length
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time

# The fields of each record (MCAP specification) as far as they fix its size: a digit is an
# integer of that many bytes, s a 4-byte-length-prefixed string, map or array (alike on disk),
# L an 8-byte-length-prefixed byte array, r the rest of the record (a message's data).
_LAYOUTS: dict[int, str] = {
    Opcode.HEADER: "ss", Opcode.FOOTER: "884", Opcode.SCHEMA: "2sss", Opcode.CHANNEL: "22sss",
    Opcode.MESSAGE: "2488r", Opcode.CHUNK: "8884sL", Opcode.MESSAGE_INDEX: "2s", Opcode.CHUNK_INDEX: "8888s8s88",
    Opcode.ATTACHMENT: "88ssL4", Opcode.ATTACHMENT_INDEX: "88888ss", Opcode.STATISTICS: "82444488s",
    Opcode.METADATA: "ss", Opcode.METADATA_INDEX: "88s", Opcode.SUMMARY_OFFSET: "188", Opcode.DATA_END: "4",
}
_NAMES = {int(op): op.name.title().replace("_", "") for op in Opcode}  # "MessageIndex", as the spec says
_COMPRESSIONS = (b"", b"lz4", b"zstd")
_PRIVATE = 0x80  # opcodes from here on are an application's own records: skipped by their length
# Where a record may start after damage: any opcode but the Header's (which is only at byte 8), with a
# length below 2**40 (the top three bytes zero), which random or compressed bytes almost never show.
_CANDIDATE = re.compile(rb"[\x02-\x0f][\x00-\xff]{5}\x00\x00\x00")

MessageTuple = tuple[int, int, int, bytes]  # channel_id, log_time, publish_time, data (parsed here: fast)


@dataclass(frozen=True)
class Damage:
    """Something of the file that could not be read, as a sentence; `truncated`: the file just ends early."""

    detail: str
    truncated: bool = False


Item = Schema | Channel | MessageTuple | list[Any] | Damage  # a chunk's records come as a list


class _Body:
    """A record's body as a stream that refuses to read past its end (mcap's readers would read short)."""

    def __init__(self, data: bytes) -> None:
        self._data = data
        self._pos = 0

    def read(self, n: int) -> bytes:
        end = self._pos + n
        if n < 0 or end > len(self._data):
            raise EOFError(f"a field of {n} bytes runs past the end of its {len(self._data)}-byte record")
        out = self._data[self._pos:end]
        self._pos = end
        return out


def _strict(data: bytes) -> ReadDataStream:
    return ReadDataStream(_Body(data))  # type: ignore[arg-type]  # read() is all it uses


def _chunk_records(chunk: Chunk) -> list[Any]:
    """A chunk's records after its CRC check and decompression (mcap's own), with the messages
    parsed here as (channel_id, log_time, publish_time, data) tuples: mcap's record objects cost
    about 5 µs a message, this a fraction. Schemas and channels are mcap's records."""
    if chunk.uncompressed_size > _MAX_UNCOMPRESSED:
        raise McapError(f"it claims {chunk.uncompressed_size} bytes uncompressed")
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    if length != chunk.uncompressed_size:
        raise McapError(f"it decompresses to {length} bytes, not the {chunk.uncompressed_size} it claims")
    data = stream.read(length)
    out: list[Any] = []
    pos = 0
    while pos < length:
        opcode, size = _HEAD.unpack_from(data, pos)
        body, pos = pos + _HEAD.size, pos + _HEAD.size + size
        if pos > length:
            raise McapError(f"a record in it claims {size} bytes; it has {length - body} left")
        if opcode == Opcode.MESSAGE:
            if size < _MESSAGE_HEAD.size:
                raise McapError(f"a message record of {size} bytes is shorter than its header")
            channel_id, _sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, body)
            out.append((channel_id, log_time, publish_time, data[body + _MESSAGE_HEAD.size:pos]))
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            inner = _strict(data[body:pos])
            out.append(Channel.read(inner) if opcode == Opcode.CHANNEL else Schema.read(inner))
    return out


class _File:
    """The bytes of one MCAP file (a mapping or bytes) and what is known of the records in it."""

    def __init__(self, buf: Any, size: int) -> None:
        self.buf = buf
        self.size = size
        self.ends_with_magic = size >= 2 * len(MAGIC) and buf[size - len(MAGIC):size] == MAGIC
        self.chunked = False  # a chunk was read: messages outside chunks are damaged records
        self.strays: list[int] = []  # where such messages were (left unread, reported once)

    def head(self, pos: int) -> tuple[int, int] | None:
        if pos + _HEAD.size > self.size:
            return None
        opcode, length = _HEAD.unpack_from(self.buf, pos)
        return int(opcode), int(length)

    def fields_size(self, pos: int, opcode: int, length: int) -> int | None:
        """The size the fields of the record at `pos` give its body, or None if they run past the file."""
        body = pos = pos + _HEAD.size
        for code in _LAYOUTS[opcode]:
            if code == "r":
                return length if pos - body <= length and body + length <= self.size else None
            if code == "s" or code == "L":
                width = 4 if code == "s" else 8
                if pos + width > self.size:
                    return None
                pos += width + (_U32 if code == "s" else _U64).unpack_from(self.buf, pos)[0]
            else:
                pos += int(code)
            if pos > self.size:
                return None
        return pos - body

    def whole(self, pos: int) -> bool:
        """A record starts at `pos` whose fields fill its length exactly (or the file ends at `pos`)."""
        if pos == self.size:
            return True
        head = self.head(pos)
        if head is None:
            return False
        opcode, length = head
        if pos + _HEAD.size + length > self.size:
            return False
        if opcode >= _PRIVATE:
            return True
        if opcode not in _LAYOUTS or self.fields_size(pos, opcode, length) != length:
            return False
        if opcode == Opcode.CHUNK:  # a known compression, the string after the times, the size and the CRC
            start = pos + _HEAD.size + 28
            n = _U32.unpack_from(self.buf, start)[0]
            return bytes(self.buf[start + 4:start + 4 + n]) in _COMPRESSIONS
        return True

    def run_of_whole(self, pos: int, most: int = 4) -> int:
        """How many whole records follow one another from `pos` on, up to `most` (the file's end or the
        footer counts as the rest of them)."""
        for n in range(most):
            head = self.head(pos)
            if pos == self.size or (head is not None and head[0] == Opcode.FOOTER and self.whole(pos)):
                return most
            if head is None or not self.whole(pos):
                return n
            pos += _HEAD.size + head[1]
        return most

    def resumes_at(self, pos: int) -> bool:
        """A record after damage: whole, and followed by a whole record, the end magic or the file's end."""
        head = self.head(pos)
        if head is None or head[0] >= _PRIVATE or not self.whole(pos):
            return False
        end = pos + _HEAD.size + head[1]
        if head[0] == Opcode.FOOTER:
            return self.buf[end:end + len(MAGIC)] == MAGIC
        return self.whole(end)

    def next_record(self, start: int) -> int | None:
        """The first position from `start` on where reading can resume, None if there is none."""
        while (match := _CANDIDATE.search(self.buf, start)) is not None:
            if self.resumes_at(match.start()):
                return match.start()
            start = match.start() + 1
        return None


def _record_name(opcode: int) -> str:
    return f"{_NAMES[opcode]} record" if opcode in _NAMES else f"record of opcode {opcode:#04x}"


def _decoded(f: _File, pos: int, opcode: int, size: int) -> Item | None:
    """The content of a whole record: a schema, a channel, a message, a chunk's records, or its damage."""
    body = f.buf[pos + _HEAD.size:pos + _HEAD.size + size]
    try:
        if opcode == Opcode.SCHEMA:
            return Schema.read(_strict(body))
        if opcode == Opcode.CHANNEL:
            return Channel.read(_strict(body))
        if opcode == Opcode.MESSAGE:
            channel_id, _sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body)
            return (channel_id, log_time, publish_time, bytes(body[_MESSAGE_HEAD.size:]))
        if opcode == Opcode.CHUNK:
            chunk = Chunk.read(_strict(body))
            try:
                return _chunk_records(chunk)
            except _DAMAGE as exc:
                return Damage(f"the chunk at byte {pos} (log times {chunk.message_start_time}.."
                              f"{chunk.message_end_time} ns) is damaged ({exc}); skipped it")
    except _DAMAGE as exc:
        return Damage(f"damaged {_record_name(opcode)} at byte {pos} ({exc}); skipped it")
    return None


def _lost(f: _File, pos: int, why: str) -> tuple[Damage, int | None]:
    """Damage at `pos`: where reading resumes, and what to say (truncated when nothing whole follows and
    the file does not end with the MCAP magic: the writer was stopped before closing it)."""
    resume = f.next_record(pos + 1)
    if resume is not None:
        return Damage(f"{why}; skipped bytes {pos}..{resume - 1} to the next whole record"), resume
    if f.ends_with_magic:
        return Damage(f"unreadable from byte {pos} to the end of the file at byte {f.size} ({why})"), None
    return Damage(f"truncated: the file ends at byte {f.size} before its footer (the writer was stopped before "
                  f"closing it); {why}", truncated=True), None


def _after_footer(f: _File, end: int) -> Damage | None:
    """What is wrong after the footer record ending at `end`: the closing magic cut, damaged, or followed."""
    tail = bytes(f.buf[end:end + len(MAGIC)])
    if tail == MAGIC:
        extra = f.size - end - len(MAGIC)
        return Damage(f"{extra} bytes after the closing MCAP magic at byte {end} ignored") if extra else None
    if len(tail) < len(MAGIC) and MAGIC.startswith(tail):
        return Damage(f"truncated: the file ends at byte {f.size} after its footer, inside the closing MCAP magic",
                      truncated=True)
    return Damage(f"the closing MCAP magic after the footer (byte {end}) is damaged")


def _footer(f: _File, pos: int, length: int) -> tuple[list[Item], int | None]:
    """The footer ends the walk: 20 bytes, then the closing magic (or the file's end, within its 8 bytes).
    A Footer opcode anywhere else is a damaged record (one bit turns a Schema record's 0x03 into 0x02)."""
    end = pos + _HEAD.size + 20
    if length == 20 and (f.buf[end:end + len(MAGIC)] == MAGIC or end + len(MAGIC) >= f.size):
        after = _after_footer(f, end)
        return ([after] if after else []), None
    damage, resume = _lost(f, pos, f"damaged record at byte {pos}: a Footer record of {length} bytes that does "
                                   "not end the file")
    return [damage], resume


def _framing(f: _File, pos: int, opcode: int, length: int) -> tuple[int | None, list[Item], int | None]:
    """How many bytes the record at `pos` has (None: not to be read), what is wrong with it, and where
    the next record starts. Its length field and its fields' own size agree, or the one more whole
    records follow wins (a few bytes of padding are allowed); else reading resumes at the next whole record."""
    name = _record_name(opcode)
    end = pos + _HEAD.size + length
    size = f.fields_size(pos, opcode, length)
    fields_end = None if size is None else pos + _HEAD.size + size
    if size == length or (size is not None and 0 < length - size <= _MAX_PADDING and f.whole(end)):
        return length, [], end
    # Either the length field or a field's own length is damaged, and the next record starts where the
    # other one points. Both may land on something that reads as a record (a flipped string length in the
    # Header pointed 16 kB on, where a message's uninitialised CDR padding happened to look like one): the
    # true one is followed by more whole records; of two true ones the nearer skips nothing.
    ends = [e for e in (fields_end, end) if e is not None and f.whole(e)]
    if ends:
        if max(ends, key=lambda e: (f.run_of_whole(e), -e)) == fields_end:
            return size, [Damage(f"damaged {name} at byte {pos}: its length field (bytes {pos + 1}..{pos + 8}) "
                                 f"says {length} bytes, its fields take {size}; read on after them")], fields_end
        fit = "do not fit" if size is None or size > length else f"take {size}, far less than"
        return None, [Damage(f"damaged {name} at byte {pos}: its fields {fit} its {length} bytes; skipped it")], end
    why = (f"a {name} at byte {pos} claims {length} bytes, the file has {f.size - pos - _HEAD.size} left"
           if end > f.size else f"damaged {name} at byte {pos}: no record follows its {length} bytes")
    damage, resume = _lost(f, pos, why)
    return None, [damage], resume


def _record(f: _File, pos: int, opcode: int, length: int) -> tuple[list[Item], int | None]:
    """A record of a known kind but the footer: framed, then what it holds."""
    size, items, resume = _framing(f, pos, opcode, length)
    if size is None:
        return items, resume
    if opcode == Opcode.MESSAGE and f.chunked:  # a flipped bit turns a MessageIndex (0x07) into a Message (0x05)
        f.strays.append(pos)
        return items, resume
    f.chunked = f.chunked or opcode == Opcode.CHUNK
    content = _decoded(f, pos, opcode, size)
    return [*items, *([content] if content is not None else [])], resume


def _step(f: _File, pos: int) -> tuple[list[Item], int | None]:
    """What the record at `pos` holds and where the next one starts (None: the walk ends)."""
    head = f.head(pos)
    if head is None:
        return [_lost(f, pos, f"the file ends inside the first 9 bytes of a record at byte {pos}")[0]], None
    opcode, length = head
    end = pos + _HEAD.size + length
    # The first record is the Header: read on by its length, a flipped opcode there costs nothing.
    misplaced = pos == len(MAGIC) and opcode != Opcode.HEADER
    header = [Damage(f"damaged Header record at byte {pos} (opcode {opcode:#04x} where the Header's 0x01 "
                     "belongs)")] if misplaced else []
    if opcode >= _PRIVATE and end <= f.size:
        return list[Item](header), end
    if opcode not in _LAYOUTS:
        damage, resume = _lost(f, pos, header[0].detail if header else
                               f"damaged record at byte {pos} (opcode {opcode:#04x} is no MCAP record)")
        return [damage], resume
    items, resume = _footer(f, pos, length) if opcode == Opcode.FOOTER else _record(f, pos, opcode, length)
    return [*header, *items], resume


def _records(f: _File) -> Iterator[Item]:
    if f.size < len(MAGIC):
        yield Damage(f"truncated: the file ends at byte {f.size} inside the MCAP magic", truncated=True)
        return
    if f.buf[:len(MAGIC)] != MAGIC:
        yield Damage("the MCAP magic (bytes 0..7) is damaged")
    pos: int | None = len(MAGIC)
    while pos is not None:
        if f.ends_with_magic and pos == f.size - len(MAGIC):  # a damaged footer opcode read as an unknown record
            yield Damage(f"no Footer record before the closing MCAP magic at byte {pos}")
            return
        if pos == f.size:
            yield (Damage(f"the file ends at byte {f.size} without a footer record") if f.ends_with_magic else
                   Damage(f"truncated: the file ends at byte {f.size} before its footer (the writer was stopped "
                          "before closing it)", truncated=True))
            return
        items, pos = _step(f, pos)
        yield from items


def walk(buf: Any, size: int) -> Iterator[Item]:
    """The schemas, channels, messages (tuples), chunks' records (lists) and damages of an MCAP file.

    `buf` holds the file's `size` bytes, which start with the MCAP magic or a prefix of it. The walk
    ends at the footer, or at the end of the file (then with a Damage that says why).
    """
    f = _File(buf, size)
    yield from _records(f)
    if f.strays:  # the records of an uncompressed chunk whose head is damaged come one by one: one note
        yield Damage(f"{len(f.strays)} Message records outside the chunks of a chunked file (from byte "
                     f"{f.strays[0]}), damaged records or the inside of a damaged chunk, were not read")


def starts_like_mcap(buf: Any, size: int) -> bool:
    """The file starts with the MCAP magic (or is a cut prefix of it), or only its first 8 bytes are
    damaged: it ends with the magic and a whole Header record follows them."""
    head = bytes(buf[:len(MAGIC)])
    if MAGIC.startswith(head):
        return True
    f = _File(buf, size)
    first = f.head(len(MAGIC))
    return f.ends_with_magic and first is not None and first[0] == Opcode.HEADER and f.whole(len(MAGIC))
