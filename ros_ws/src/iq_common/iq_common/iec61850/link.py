"""A raw Ethernet link on one interface (Linux AF_PACKET): the process bus without an IP stack.

`RawLink(ifname)` opens a SOCK_RAW packet socket bound to the interface and hands over whole frames
(destination MAC onwards, no FCS) of the selected EtherTypes, bare or under one 802.1Q tag, each with
the kernel's receive timestamp (SO_TIMESTAMPNS, CLOCK_REALTIME in ns): the time the frame reached the
host, not the time Python got round to it.

- Selection happens twice: a classic BPF filter attached to the socket keeps the kernel from waking
  the process for other traffic (ARP, IPv6 neighbour discovery, PTP), and the same test runs again on
  each frame received (frames queued before the filter, and a guard against the filter itself).
- Linux takes a VLAN tag off a received frame before a packet socket sees it (the tag travels beside
  the frame, as PACKET_AUXDATA); the tag is put back where it was, so a frame reads as it was on the
  wire, as libpcap shows it.
- Frames this host sends on the interface are not received (a subscriber must not hear its own
  publisher) unless `outgoing=True` (a capture of the wire).

Opening needs CAP_NET_RAW; a missing interface or permission is a `RawLinkError` (LabError) in one
line. A socket belongs to the network namespace of the thread that opened it, and stays there.
"""

from __future__ import annotations

import ctypes
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterable
from types import TracebackType

from iq_common.errors import LabError
from iq_common.iec61850._frame import ETHERTYPE_GOOSE, ETHERTYPE_SV, ETHERTYPE_VLAN as _ETHERTYPE_VLAN

__all__ = ["RawLinkError", "RawLink", "LinkWorker", "ethertype_of", "ETHERTYPE_SV", "ETHERTYPE_GOOSE"]

_ETH_P_ALL = 0x0003
# Linux constants (include/uapi/asm-generic/socket.h, linux/if_packet.h); Python's socket module lacks them.
_SOL_PACKET = 263
_PACKET_AUXDATA = 8
_SO_ATTACH_FILTER = 26
_SO_TIMESTAMPNS = 35  # SCM_TIMESTAMPNS is the same number
_TP_STATUS_VLAN_VALID = 1 << 4
_TP_STATUS_VLAN_TPID_VALID = 1 << 6
_PACKET_OUTGOING = 4
_AUXDATA = struct.Struct("=IIIHHHH")  # tp_status, tp_len, tp_snaplen, tp_mac, tp_net, tp_vlan_tci, tp_vlan_tpid
_TIMESPEC = struct.Struct("=qq")
_ANCILLARY = socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(_AUXDATA.size)
_MAX_RECV = 65536
_RCVBUF = 4 << 20  # 1 s of 4000 frames/s with room; the kernel caps it at net.core.rmem_max


def ethertype_of(frame: bytes) -> int:
    """A frame's EtherType (at least 14 bytes: destination, source, type), the one under an 802.1Q tag if
    it has one."""
    ethertype = (frame[12] << 8) | frame[13]
    if ethertype == _ETHERTYPE_VLAN and len(frame) >= 18:
        ethertype = (frame[16] << 8) | frame[17]
    return ethertype


class RawLinkError(LabError, OSError):
    """A raw link that cannot be opened or used."""


def _bpf(ethertypes: tuple[int, ...]) -> bytes:
    """Accept a frame whose EtherType, or whose EtherType after one 802.1Q tag, is one of ethertypes."""
    ld_h_abs, jeq_k, ret_k = 0x28, 0x15, 0x06
    m = len(ethertypes)
    reject, accept = 2 * m + 3, 2 * m + 4
    prog = [(ld_h_abs, 0, 0, 12)]
    prog += [(jeq_k, accept - (2 + i), 0, e) for i, e in enumerate(ethertypes)]
    prog.append((jeq_k, 0, reject - (m + 2), _ETHERTYPE_VLAN))
    prog.append((ld_h_abs, 0, 0, 16))
    prog += [(jeq_k, accept - (m + 4 + i), 0, e) for i, e in enumerate(ethertypes)]
    prog += [(ret_k, 0, 0, 0), (ret_k, 0, 0, _MAX_RECV)]
    return b"".join(struct.pack("=HBBI", *ins) for ins in prog)


class RawLink:
    """Send and receive raw Ethernet frames of the selected EtherTypes on one interface."""

    def __init__(self, ifname: str, ethertypes: Iterable[int] = (ETHERTYPE_SV, ETHERTYPE_GOOSE), *,
                 outgoing: bool = False) -> None:
        self.ifname = ifname
        self.ethertypes = tuple(ethertypes)
        if not 1 <= len(self.ethertypes) <= 32 or any(
                not isinstance(e, int) or not 0x0600 <= e <= 0xFFFF or e == _ETHERTYPE_VLAN for e in self.ethertypes):
            raise RawLinkError(f"EtherTypes {self.ethertypes!r}: give 1 to 32 values in 0x0600..0xFFFF (not 0x8100)")
        self._wanted = frozenset(self.ethertypes)
        self._outgoing = outgoing
        try:
            socket.if_nametoindex(ifname)
        except (OSError, ValueError):
            raise RawLinkError(f"no network interface {ifname!r} here") from None
        try:
            # Protocol 0: nothing is received until bind() names the interface and the protocol.
            sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, 0)
        except PermissionError:
            raise RawLinkError(f"raw sockets are not permitted here (opening {ifname} needs CAP_NET_RAW, "
                               f"e.g. root)") from None
        try:
            sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            sock.setsockopt(_SOL_PACKET, _PACKET_AUXDATA, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
            program = _bpf(self.ethertypes)
            buffer = ctypes.create_string_buffer(program, len(program))
            # struct sock_fprog { unsigned short len; struct sock_filter *filter; }: the kernel copies it.
            sock.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER,
                            struct.pack("HP", len(program) // 8, ctypes.addressof(buffer)))
            sock.bind((ifname, _ETH_P_ALL))
            sock.setblocking(False)
            self.mac = sock.getsockname()[4].hex(":")
        except OSError as exc:
            sock.close()
            raise RawLinkError(f"cannot open a raw link on {ifname}: {exc.strerror or exc}") from None
        self._sock: socket.socket | None = sock

    def _socket(self) -> socket.socket:
        if self._sock is None:
            raise RawLinkError(f"the raw link on {self.ifname} is closed")
        return self._sock

    def fileno(self) -> int:
        return self._socket().fileno()

    def send(self, frame: bytes) -> None:
        """Send one frame as given (destination MAC onwards; the interface adds the FCS)."""
        sock = self._socket()
        try:
            sent = sock.send(frame)
        except BlockingIOError:  # the device queue is full for a moment: wait for room once
            select.select([], [sock], [], 0.1)
            try:
                sent = sock.send(frame)
            except OSError as exc:
                raise RawLinkError(f"send on {self.ifname}: {exc.strerror or exc}") from None
        except OSError as exc:
            raise RawLinkError(f"send on {self.ifname}: {exc.strerror or exc}") from None
        if sent != len(frame):
            raise RawLinkError(f"send on {self.ifname}: {sent} of {len(frame)} bytes went out")

    def recv(self, timeout_s: float | None) -> tuple[int, bytes] | None:
        """The next frame of the selected EtherTypes and its kernel receive time (ns since 1970 UTC),
        or None when none came within timeout_s (None: wait without limit; 0: only what is queued)."""
        sock = self._socket()
        deadline = None if timeout_s is None else time.monotonic() + max(timeout_s, 0.0)
        while True:
            try:
                data, ancillary, flags, address = sock.recvmsg(_MAX_RECV, _ANCILLARY)
            except BlockingIOError:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                if not select.select([sock], [], [], remaining)[0]:
                    return None
                continue
            except OSError as exc:
                raise RawLinkError(f"receive on {self.ifname}: {exc.strerror or exc}") from None
            if flags & socket.MSG_TRUNC or len(data) < 14:
                continue
            if address[2] == _PACKET_OUTGOING and not self._outgoing:
                continue
            t_ns = None
            for level, kind, payload in ancillary:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
                    sec, nsec = _TIMESPEC.unpack_from(payload)
                    t_ns = sec * 1_000_000_000 + nsec
                elif level == _SOL_PACKET and kind == _PACKET_AUXDATA and len(payload) >= _AUXDATA.size:
                    status, _, _, _, _, tci, tpid = _AUXDATA.unpack_from(payload)
                    if status & _TP_STATUS_VLAN_VALID:
                        tpid = tpid if status & _TP_STATUS_VLAN_TPID_VALID and tpid else _ETHERTYPE_VLAN
                        data = data[:12] + struct.pack(">HH", tpid, tci) + data[12:]
            if not self._selected(data):
                continue
            return (time.time_ns() if t_ns is None else t_ns), data

    def _selected(self, frame: bytes) -> bool:
        return ethertype_of(frame) in self._wanted

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> RawLink:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class LinkWorker:
    """A node's thread on a raw link: `start()` it, read `stopping` in its loop; `stop()` (from finish and
    from destroy_node, once or twice) sets it, notifies `wake`, the condition the thread waits on if it has
    one, joins it and closes the link."""

    def __init__(self, link: RawLink, target: Callable[[], None], name: str,
                 wake: threading.Condition | None = None) -> None:
        self.link = link
        self._event = threading.Event()
        self._wake = wake
        self._thread = threading.Thread(target=target, name=name, daemon=True)

    @property
    def stopping(self) -> bool:
        return self._event.is_set()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._event.set()
        if self._wake is not None:
            with self._wake:
                self._wake.notify()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self.link.close()
