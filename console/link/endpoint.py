"""A non-blocking UDP socket for the 1 kHz loop: send never waits, receive drains until the socket is empty.

The loop must never block on the network, so the socket is non-blocking and :meth:`Endpoint.drain` reads
until ``EAGAIN`` (bounded per call, so a flood cannot stall a tick). The socket is not connected: a peer
that is down makes ``sendto`` fail silently instead of turning the next receive into an error, and
datagrams from any other address are dropped and counted (``rejected_foreign``) rather than parsed.

Arrival times come from the kernel (``SO_TIMESTAMPNS``, Linux) when it offers them: the time the datagram
reached the host, not the time the loop got round to reading it.
"""

from __future__ import annotations

import socket
import struct
import sys
import time

#: Linux's SO_TIMESTAMPNS (asm-generic/socket.h); Python's socket module does not export it.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESPEC = struct.Struct("@qq")
#: Upper bound on datagrams read per drain: a flood costs at most this many parses per tick.
MAX_PER_DRAIN = 256
#: Receive buffer: ~200 ms of 1 kHz traffic, so a late tick loses nothing.
RCVBUF_BYTES = 1 << 17


def addr_str(addr: tuple | None) -> str | None:
    return None if addr is None else f"{addr[0]}:{addr[1]}"


def resolve(host: str, port: int) -> tuple[str, int]:
    """An IPv4 ``(address, port)`` (the link speaks IPv4, as the Raven II's ITP does)."""
    return socket.gethostbyname(host), int(port)


class Endpoint:
    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 0), peer: tuple[str, int] | None = None):
        self.peer = resolve(*peer) if peer is not None else None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            self.sock.bind(resolve(*bind))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.address: tuple[str, int] = self.sock.getsockname()
        self.closed = False
        self._kernel_time = False
        if sys.platform.startswith("linux"):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self._kernel_time = True
            except OSError:
                pass
        self._anc = socket.CMSG_SPACE(_TIMESPEC.size)
        self._buf = bytearray(2048)
        self.foreign = 0
        self.send_errors = 0

    def send(self, data: bytes, addr: tuple[str, int] | None = None) -> bool:
        target = addr or self.peer
        if target is None:  # as sendto() would raise for a missing address
            raise TypeError("send: no address given and no peer")
        try:
            self.sock.sendto(data, target)
            return True
        except OSError:  # buffer full, or the peer's host unreachable: the watchdog notices the rest
            self.send_errors += 1
            return False

    def drain(self, max_n: int = MAX_PER_DRAIN, only_peer: bool = True) -> list[tuple[bytes, tuple, int]]:
        """Datagrams waiting now, as ``(data, source, arrival_ns)`` with ``arrival_ns`` on ``time.time_ns``'s
        clock; with ``only_peer`` those from other addresses are counted in :attr:`foreign` and dropped."""
        out: list[tuple[bytes, tuple, int]] = []
        if self.closed:  # a closed device still answers link_health(): nothing more arrives
            return out
        for _ in range(max_n):
            anc: list[tuple[int, int, bytes]] | tuple[()]
            try:
                if self._kernel_time:
                    n, anc, _flags, src = self.sock.recvmsg_into([self._buf], self._anc)
                else:
                    n, src = self.sock.recvfrom_into(self._buf)
                    anc = ()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ECONNREFUSED surfaced by some stacks: nothing to read
                break
            if only_peer and self.peer is not None and src != self.peer:
                self.foreign += 1
                continue
            t_ns = 0
            for level, kind, data in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
                    sec, nsec = _TIMESPEC.unpack_from(data)
                    t_ns = sec * 1_000_000_000 + nsec
            out.append((bytes(self._buf[:n]), src, t_ns or time.time_ns()))
        return out

    def close(self) -> None:
        self.closed = True
        self.sock.close()
