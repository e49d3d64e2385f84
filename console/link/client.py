"""The console's end of one device link: send commands, poll telemetry, keep the watchdog and the statistics.

Every call returns at once (non-blocking socket). A datagram that fails to decode, comes from another
address, answers a command older than the watchdog, or is a duplicate / out of order / late is dropped and
counted; the newest good telemetry of each poll is returned.

The watchdog (``WATCHDOG_S``, 30 ms, the dVRK's and Raven II's figure): the link is "lost" when no good
telemetry came for 30 ms *while a command was waiting for its answer* that long. A console that sent
nothing (still starting, or its loop overran) has not lost its link; a device that stops answering, or a
network that stops carrying, trips it 30 ms after the first unanswered command.
"""

from __future__ import annotations

import secrets
import time

from console.config import WATCHDOG_S
from console.link import wire
from console.link.endpoint import Endpoint, addr_str
from console.link.seq import SequenceWindow, Verdict
from console.link.stats import LinkStats

#: Health dictionaries are rebuilt at most this often (percentiles cost ~20 us; status is always fresh).
HEALTH_REFRESH_NS = 50_000_000
#: How long a new link waits for its device's first answer before the loop starts (a present device answers
#: in well under a millisecond; an absent one must not stall a Reset for long).
CONNECT_WAIT_S = 0.25


def new_session() -> int:
    """A random non-zero 32-bit session id: a restarted sender is recognisable as such."""
    return secrets.randbits(32) | 1


class LinkClient:
    def __init__(
        self,
        peer: tuple[str, int],
        telemetry: wire.MsgType,
        *,
        bind: tuple[str, int] | None = None,
        kind: str = "udp",
        watchdog_s: float = WATCHDOG_S,
        clock_ns=time.monotonic_ns,
        key: bytes | None = None,
    ):
        #: The link's shared key: with one, every datagram out is authenticated and every one in must be.
        self.key = key
        local = "127.0.0.1" if peer[0] in ("127.0.0.1", "localhost") else "0.0.0.0"
        self.endpoint = Endpoint(bind or (local, 0), peer)
        self.telemetry = telemetry
        self.kind = kind
        self.watchdog_ns = int(watchdog_s * 1e9)
        self.clock_ns = clock_ns
        self.session = new_session()
        self.sequence = 0
        self.window = SequenceWindow()
        self.stats = LinkStats()
        self.last: wire.Datagram | None = None
        self._last_rx_ns: int | None = None
        #: When the oldest command not yet followed by good telemetry was sent (None: all answered).
        self._unanswered_since_ns: int | None = None
        self._lost_since_ns: int | None = None
        self._was_ok = False
        self._health: dict = {}
        self._health_ns = -HEALTH_REFRESH_NS

    # traffic ------------------------------------------------------------------------------------------
    def send(self, msg_type: wire.MsgType, values=()) -> None:
        self.sequence = (self.sequence + 1) & 0xFFFFFFFF or 1
        t_ns = time.time_ns()
        last = self.last
        data = wire.encode(
            msg_type, self.session, self.sequence, values,
            ack=last.sequence if last else 0, t_send_ns=t_ns, t_echo_ns=last.t_send_ns if last else 0,
            key=self.key,
        )  # fmt: skip
        self.stats.on_send(self.sequence, t_ns)
        if self._unanswered_since_ns is None:
            self._unanswered_since_ns = self.clock_ns()
        if not self.endpoint.send(data):
            self.stats.bump("tx_errors")

    def poll(self) -> wire.Datagram | None:
        """Read everything waiting; the newest good telemetry datagram, or None."""
        newest = None
        for data, _src, t_rx_ns in self.endpoint.drain():
            d = self._accept(data, t_rx_ns)
            if d is not None:
                newest = d
        foreign = self.endpoint.foreign
        if foreign:
            self.stats.bump("rejected_foreign", foreign)
            self.endpoint.foreign = 0
        if newest is not None:
            self.last = newest
            self._last_rx_ns = self.clock_ns()
            self._unanswered_since_ns = None
        return newest

    def _accept(self, data: bytes, t_rx_ns: int) -> wire.Datagram | None:
        st = self.stats
        try:
            d = wire.decode(data, self.key)
        except wire.WireError as exc:
            st.bump(f"rejected_{exc.kind}")
            return None
        if d.type != self.telemetry:
            st.bump("rejected_type")
            return None
        # Telemetry answering a command older than the watchdog describes a device state that old: late.
        if d.t_echo_ns and t_rx_ns - d.t_echo_ns > self.watchdog_ns:
            st.bump("dropped_late")
            return None
        verdict = self.window.check(d.session, d.sequence, peer_silent=not self.ok)
        if not verdict.accepted:
            st.bump({Verdict.FOREIGN_SESSION: "rejected_session"}.get(verdict, f"dropped_{verdict.value}"))
            return None
        if verdict is Verdict.NEW_SESSION:
            st.bump("peer_restarts")
            st.restart_receive()
        st.bump("gaps", self.window.last_gap)
        st.on_receive(d.sequence, t_rx_ns)
        st.on_reply(d.ack, d.t_echo_ns, t_rx_ns)
        return d

    def wait_first(self, send_probe, timeout_s: float = CONNECT_WAIT_S) -> bool:
        """Probe until the device answers (construction only, never in a tick); True if it did."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            send_probe()
            t_next = time.monotonic() + 0.002
            while time.monotonic() < t_next:
                if self.poll() is not None:
                    return True
                time.sleep(0.0002)
        return False

    # health -------------------------------------------------------------------------------------------
    @property
    def ok(self) -> bool:
        if self._last_rx_ns is None:
            return False
        now = self.clock_ns()
        if now - self._last_rx_ns <= self.watchdog_ns:
            return True
        waiting = self._unanswered_since_ns
        return waiting is None or now - waiting <= self.watchdog_ns

    def status(self) -> str:
        ok = self.ok
        if self._was_ok and not ok:
            self.stats.bump("watchdog_trips")
            self._lost_since_ns = self.clock_ns()
        self._was_ok = ok
        return "ok" if ok else "lost"

    def health(self, extra: dict | None = None) -> dict:
        """``status`` and ``counters`` (fresh), ``kind``, round trip and loss (refreshed every 50 ms)."""
        status = self.status()
        now = self.clock_ns()
        if now - self._health_ns >= HEALTH_REFRESH_NS:
            s = self.stats.summary(time.time_ns())
            s["peer"] = addr_str(self.endpoint.peer)
            s["local"] = addr_str(self.endpoint.address)
            self._health, self._health_ns = s, now
        h = dict(self._health)
        h["counters"] = dict(self.stats.counters)  # cheap, and must agree with the fresh status
        h["status"], h["kind"] = status, self.kind
        h["last_rx_age_ms"] = None if self._last_rx_ns is None else (now - self._last_rx_ns) * 1e-6
        # Monotonic (CLOCK_MONOTONIC, shared by the host's processes): when the watchdog last tripped.
        h["lost_since_ns"] = self._lost_since_ns
        h["watchdog_ms"] = self.watchdog_ns * 1e-6
        if extra:
            h.update(extra)
        return h

    def close(self) -> None:
        self.endpoint.close()
