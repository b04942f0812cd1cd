"""Process-bus captures: a pcapng writer and a reader of pcapng and classic pcap.

pcapng (IETF draft-ietf-opsawg-pcapng; every block is type (4), total length (4), body padded to 32
bits, total length again):

- Section Header Block 0x0A0D0D0A: byte-order magic 0x1A2B3C4D, version 1.0, section length -1
  (unknown), options (shb_userappl, 4).
- Interface Description Block 0x00000001: link type (1: Ethernet), reserved, snap length, options:
  if_name (2), if_tsresol (9; 9 is 10^-9 s, the high bit set means 2^-n; absent means 10^-6 s),
  if_tsoffset (14: seconds added to every timestamp).
- Enhanced Packet Block 0x00000006: interface id, timestamp high and low 32 bits (in if_tsresol units),
  captured length, original length, the packet, options.
- Simple Packet Block 0x00000003: original length and the packet, of interface 0, no timestamp.

The writer writes one Section Header, one Interface Description per interface name (on first use;
if_tsresol 9, linktype 1) and an Enhanced Packet Block per frame, each block in one unbuffered write:
a process killed at any moment leaves a file that reads up to its last whole block.

Classic pcap: a 24-byte header (magic 0xA1B2C3D4 for microseconds, 0xA1B23C4D for nanoseconds, in the
writer's byte order; version, zone, sigfigs, snap length, link type) and per packet 16 bytes (seconds,
sub-second, captured and original length) before the packet.

The reader takes both byte orders, any if_tsresol and several sections. A truncated or damaged last
block is reported once as a warning (`CaptureTruncatedWarning`, or the caller's on_warning) and reading
stops there, with every frame before it delivered; packets of a non-Ethernet interface are skipped with
one warning per interface. A file that is neither pcapng nor pcap is refused with a `CaptureError`
naming it.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, NamedTuple

from iq_common.errors import LabError

__all__ = ["CaptureError", "CaptureTruncatedWarning", "CapturedFrame", "PcapngWriter", "read_frames",
           "LINKTYPE_ETHERNET"]

LINKTYPE_ETHERNET = 1
_SHB, _IDB, _SPB, _EPB = 0x0A0D0D0A, 0x00000001, 0x00000003, 0x00000006
_BYTE_ORDER_MAGIC = 0x1A2B3C4D
_OPT_END, _IF_NAME, _IF_TSRESOL, _IF_TSOFFSET, _SHB_USERAPPL = 0, 2, 9, 14, 4
_PCAP_US, _PCAP_NS = 0xA1B2C3D4, 0xA1B23C4D
_SNAPLEN = 262144
_MAX_BLOCK = 1 << 24  # no block of a process-bus capture comes near 16 MiB; a larger length is damage


class CaptureError(LabError, ValueError):
    """A file that is not a readable pcapng or pcap capture, or a writer used wrongly."""


class CaptureTruncatedWarning(LabError, UserWarning):
    """A capture ends in a partial or damaged block: the frames before it were read (a warning category)."""


class CapturedFrame(NamedTuple):
    t_ns: int | None  # ns since 1970 UTC; None for a Simple Packet Block (it has no timestamp)
    frame: bytes
    interface: str  # if_name, or "if<n>" for an interface without one (classic pcap: "if0")


def _pad4(n: int) -> int:
    return -n % 4


def _option(code: int, value: bytes) -> bytes:
    return struct.pack("<HH", code, len(value)) + value + bytes(_pad4(len(value)))


def _block(kind: int, body: bytes) -> bytes:
    total = 12 + len(body)
    return struct.pack("<II", kind, total) + body + struct.pack("<I", total)


class PcapngWriter:
    """Frames to a pcapng file with nanosecond timestamps (little endian, one section)."""

    def __init__(self, path: str | Path, application: str = "IQ Relay Lab") -> None:
        self.path = Path(path)
        try:
            self._file: BinaryIO | None = open(self.path, "wb", buffering=0)
        except OSError as exc:
            raise CaptureError(f"{self.path}: cannot write a capture: {exc.strerror or exc}") from None
        self._interfaces: dict[str, int] = {}
        body = struct.pack("<IHHq", _BYTE_ORDER_MAGIC, 1, 0, -1)
        body += _option(_SHB_USERAPPL, application.encode("utf-8")) + _option(_OPT_END, b"")
        self._write(_block(_SHB, body))

    def _write(self, block: bytes) -> None:
        if self._file is None:
            raise CaptureError(f"{self.path}: the capture is closed")
        view = memoryview(block)
        while view:  # one write() per block normally; a short write is finished, never left half
            done = self._file.write(view)
            view = view[done or 0:]

    def _interface(self, name: str) -> int:
        index = self._interfaces.get(name)
        if index is None:
            body = struct.pack("<HHI", LINKTYPE_ETHERNET, 0, _SNAPLEN)
            body += (_option(_IF_NAME, name.encode("utf-8")) + _option(_IF_TSRESOL, bytes((9,)))
                     + _option(_OPT_END, b""))
            self._write(_block(_IDB, body))
            index = self._interfaces[name] = len(self._interfaces)
        return index

    def write(self, frame: bytes, t_ns: int, interface: str = "eth0") -> None:
        """One Ethernet frame (without FCS) captured at t_ns (ns since 1970 UTC) on interface."""
        if not 0 <= t_ns < 1 << 64:
            raise CaptureError(f"{self.path}: timestamp {t_ns} ns is outside the 64-bit range of pcapng")
        index = self._interface(interface)
        body = struct.pack("<IIIII", index, t_ns >> 32, t_ns & 0xFFFFFFFF, len(frame), len(frame))
        self._write(_block(_EPB, body + bytes(frame) + bytes(_pad4(len(frame)))))

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> PcapngWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class _Interface(NamedTuple):
    name: str
    linktype: int
    units_per_s: int  # of the timestamps
    offset_s: int


def _tsresol(value: int) -> int:
    return 2 ** (value & 0x7F) if value & 0x80 else 10 ** value


def _options(body: bytes, pos: int, order: str) -> dict[int, bytes]:
    """The options from pos to the end of a block body (the first of each code); malformed ones end the list."""
    out: dict[int, bytes] = {}
    while pos + 4 <= len(body):
        code, length = struct.unpack_from(order + "HH", body, pos)
        if code == _OPT_END or pos + 4 + length > len(body):
            break
        out.setdefault(code, body[pos + 4:pos + 4 + length])
        pos += 4 + length + _pad4(length)
    return out


def _to_ns(ts: int, iface: _Interface) -> int:
    return (ts * 1_000_000_000) // iface.units_per_s + iface.offset_s * 1_000_000_000


def read_frames(path: str | Path, on_warning: Callable[[str], None] | None = None) -> Iterator[CapturedFrame]:
    """Every Ethernet frame of a pcapng or pcap file, in file order: (t_ns, frame, interface)."""
    path = Path(path)

    def warn(message: str) -> None:
        if on_warning is not None:
            on_warning(message)
        else:
            warnings.warn(message, CaptureTruncatedWarning, stacklevel=3)

    try:
        f = open(path, "rb")
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read a capture: {exc.strerror or exc}") from None
    with f:
        head = f.read(4)
        if len(head) == 4 and struct.unpack("<I", head)[0] == _SHB:
            yield from _pcapng(path, f, head, warn)
            return
        if len(head) == 4 and {struct.unpack("<I", head)[0], struct.unpack(">I", head)[0]} & {_PCAP_US, _PCAP_NS}:
            yield from _pcap(path, f, head, warn)
            return
    raise CaptureError(f"{path}: neither a pcapng nor a pcap capture (first bytes {head.hex() or 'none'})")


def _pcapng(path: Path, f: BinaryIO, head: bytes, warn: Callable[[str], None]) -> Iterator[CapturedFrame]:
    order = "<"
    interfaces: list[_Interface] = []
    skipped: set[int] = set()
    count = 0
    first = True
    while True:
        at = f.tell() - len(head)
        rest = f.read(8 - len(head))
        head8 = head + rest
        head = b""
        if not head8:
            return
        if len(head8) < 8:
            warn(f"{path}: capture truncated in a block header at byte {at}; {count} frames read")
            return
        kind_le = struct.unpack_from("<I", head8)[0]
        if kind_le == _SHB:  # the byte-order magic follows: it sets the order of this section
            magic = f.read(4)
            if len(magic) < 4:
                warn(f"{path}: capture truncated in a section header at byte {at}; {count} frames read")
                return
            if struct.unpack("<I", magic)[0] == _BYTE_ORDER_MAGIC:
                order = "<"
            elif struct.unpack(">I", magic)[0] == _BYTE_ORDER_MAGIC:
                order = ">"
            else:
                if first:
                    raise CaptureError(f"{path}: a pcapng section header without its byte-order magic")
                warn(f"{path}: damaged section header at byte {at}; {count} frames read")
                return
            prefix = magic
        else:
            prefix = b""
        kind, total = struct.unpack_from(order + "II", head8)
        if total < 12 + len(prefix) or total % 4 or total > _MAX_BLOCK:
            if first:
                raise CaptureError(f"{path}: a pcapng section header of impossible length {total}")
            warn(f"{path}: damaged block (length {total}) at byte {at}; {count} frames read")
            return
        raw = f.read(total - 8 - len(prefix))
        if len(raw) < total - 8 - len(prefix):
            warn(f"{path}: capture truncated in a block at byte {at} ({total} bytes announced, "
                 f"{8 + len(prefix) + len(raw)} there); {count} frames read")
            return
        body = prefix + raw[:-4]
        if struct.unpack_from(order + "I", raw, len(raw) - 4)[0] != total:
            warn(f"{path}: damaged block at byte {at} (its two lengths differ); {count} frames read")
            return
        first = False
        if kind == _SHB:
            interfaces = []
            skipped = set()
        elif kind == _IDB:
            if len(body) < 8:
                warn(f"{path}: damaged interface description at byte {at}; {count} frames read")
                return
            linktype = struct.unpack_from(order + "H", body)[0]
            opts = _options(body, 8, order)
            name = opts[_IF_NAME].decode("utf-8", "replace") if _IF_NAME in opts else f"if{len(interfaces)}"
            resol = _tsresol(opts[_IF_TSRESOL][0]) if opts.get(_IF_TSRESOL) else 10 ** 6
            offset = struct.unpack(order + "q", opts[_IF_TSOFFSET])[0] if len(opts.get(_IF_TSOFFSET, b"")) == 8 else 0
            interfaces.append(_Interface(name, linktype, resol, offset))
        elif kind in (_EPB, _SPB):
            if kind == _EPB:
                if len(body) < 20:
                    warn(f"{path}: damaged packet block at byte {at}; {count} frames read")
                    return
                index, high, low, captured, _original = struct.unpack_from(order + "IIIII", body)
                start = 20
            else:
                if len(body) < 4:
                    warn(f"{path}: damaged packet block at byte {at}; {count} frames read")
                    return
                index, captured, start = 0, struct.unpack_from(order + "I", body)[0], 4
                captured = min(captured, len(body) - 4)
            if index >= len(interfaces) or start + captured > len(body):
                warn(f"{path}: damaged packet block at byte {at} (interface {index}, {captured} bytes); "
                     f"{count} frames read")
                return
            iface = interfaces[index]
            if iface.linktype != LINKTYPE_ETHERNET:
                if index not in skipped:
                    skipped.add(index)
                    warn(f"{path}: interface {iface.name} has link type {iface.linktype}, not Ethernet: "
                         f"its packets are skipped")
                continue
            t_ns = _to_ns((high << 32) | low, iface) if kind == _EPB else None
            count += 1
            yield CapturedFrame(t_ns, body[start:start + captured], iface.name)
        # other blocks (name resolution, statistics, custom) carry no frames


def _pcap(path: Path, f: BinaryIO, head: bytes, warn: Callable[[str], None]) -> Iterator[CapturedFrame]:
    order = "<" if struct.unpack("<I", head)[0] in (_PCAP_US, _PCAP_NS) else ">"
    per_s = 10 ** 9 if struct.unpack(order + "I", head)[0] == _PCAP_NS else 10 ** 6
    rest = f.read(20)
    if len(rest) < 20:
        raise CaptureError(f"{path}: a pcap file header of {4 + len(rest)} bytes (24 expected)")
    linktype = struct.unpack_from(order + "I", rest, 16)[0] & 0xFFFF  # the upper bits carry FCS flags
    if linktype != LINKTYPE_ETHERNET:
        warn(f"{path}: link type {linktype}, not Ethernet: its packets are skipped")
        return
    count = 0
    while True:
        at = f.tell()
        record = f.read(16)
        if not record:
            return
        if len(record) < 16:
            warn(f"{path}: capture truncated in a packet header at byte {at}; {count} frames read")
            return
        sec, sub, captured, _original = struct.unpack(order + "IIII", record)
        if captured > _MAX_BLOCK or sub >= per_s:
            warn(f"{path}: damaged packet header at byte {at}; {count} frames read")
            return
        frame = f.read(captured)
        if len(frame) < captured:
            warn(f"{path}: capture truncated in a packet at byte {at}; {count} frames read")
            return
        count += 1
        yield CapturedFrame(sec * 1_000_000_000 + sub * (1_000_000_000 // per_s), frame, "if0")
