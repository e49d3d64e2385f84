"""Sequence numbers on the receiving side: each datagram is used at most once and never out of order.

A device link carries state, not a stream: only the newest datagram matters, so anything that arrives after
a newer one is dropped (never applied backwards). What was dropped is told apart for the counters:

* **duplicate**: a sequence number already seen (a replay, or the network doubled the datagram);
* **out of order**: older than the newest but not seen before (overtaken on the way);
* **late**: older than the 64-datagram window, too old to tell; the caller also calls stale telemetry late
  (it answers a command sent longer ago than the watchdog);
* **gap**: sequence numbers skipped by an accepted datagram (lost, or still on the way);
* **far ahead**: more than :data:`MAX_JUMP` ahead of the newest while the peer is live. A live peer's
  numbers advance by one per datagram, so such a jump is a forgery or corruption: taken, it would make every
  genuine datagram after it "late" for good. After a silence (a real outage, during which the peer kept
  counting) the jump is taken: the window resynchronises only when the stream it protects is quiet.

Sequence numbers are per sender *session* (a random id each process start), so a restarted peer is not
mistaken for a replay. A new session is adopted only after the current one has been silent for the watchdog
period: datagrams of a second sender interleaved with a live one are rejected (``foreign_session``).

The Interoperable Teleoperation Protocol (Raven II) has no session; :func:`itp_check` follows the Raven's
own rule instead (``uw-biorobotics/raven2``, ``src/raven/network_layer.cpp``, ``network_process``).

References: RFC 4303 section 3.4.3 (the sliding anti-replay window).
"""

from __future__ import annotations

from enum import StrEnum

WINDOW = 64
_MASK = (1 << WINDOW) - 1
#: Largest forward jump taken from a live peer: a second of datagrams at 1 kHz.
MAX_JUMP = 1000


class Verdict(StrEnum):
    ACCEPT = "accept"
    NEW_SESSION = "new_session"  # accepted: first datagram of a (re)started peer
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"
    LATE = "late"
    FAR_AHEAD = "far_ahead"
    FOREIGN_SESSION = "foreign_session"

    @property
    def accepted(self) -> bool:
        return self in (Verdict.ACCEPT, Verdict.NEW_SESSION)


def seq_diff(a: int, b: int) -> int:
    """``a - b`` for 32-bit sequence numbers that wrap: positive when ``a`` is newer."""
    return ((a - b + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)


class SequenceWindow:
    """Receiver state for one peer: its session, the newest accepted sequence and the 64-bit seen-mask."""

    def __init__(self) -> None:
        self.session: int | None = None
        self.highest = 0
        self._seen = 0  # bit k: sequence highest - k was accepted or seen
        self.restarts = 0
        #: Sequence numbers skipped by the last accepted datagram.
        self.last_gap = 0

    def check(self, session: int, sequence: int, *, peer_silent: bool = False) -> Verdict:
        """Classify one datagram and, when accepted, record it. ``peer_silent``: the current session has
        sent nothing valid for the watchdog period, so a different session may take over."""
        self.last_gap = 0
        if self.session != session:
            if self.session is not None and not peer_silent:
                return Verdict.FOREIGN_SESSION
            restarted = self.session is not None
            self.session, self.highest, self._seen = session, sequence, 1
            self.restarts += int(restarted)
            return Verdict.NEW_SESSION if restarted else Verdict.ACCEPT
        d = seq_diff(sequence, self.highest)
        if d > MAX_JUMP and not peer_silent:
            return Verdict.FAR_AHEAD
        if d > 0:
            self.last_gap = d - 1
            self._seen = ((self._seen << d) | 1) & _MASK if d < WINDOW else 1
            self.highest = sequence
            return Verdict.ACCEPT
        if d == 0:
            return Verdict.DUPLICATE
        k = -d
        if k >= WINDOW:
            return Verdict.LATE
        if (self._seen >> k) & 1:
            return Verdict.DUPLICATE
        self._seen |= 1 << k  # a second copy of it is then a duplicate
        return Verdict.OUT_OF_ORDER


def itp_check(last: int, sequence: int) -> tuple[str, int]:
    """The Raven II's acceptance rule for ITP sequence numbers: ``(verdict, new_last)``.

    Same order of tests as ``network_process`` in ``src/raven/network_layer.cpp``: 0 asks for a reflection
    (not used for motion), a skip is accepted (the Raven drops that datagram and only resynchronises; the
    console applies it, since it is still the newest command), equal is a duplicate, newer is accepted, more
    than 1000 behind resets the numbering (the datagram itself is not applied), anything else is out of
    order. Comparisons are unsigned, as in the C source.
    """
    if sequence == 0:
        return "reflect", last
    if sequence > last + 1:
        return "gap", sequence
    if sequence == last:
        return "duplicate", last
    if sequence > last:
        return "accept", sequence
    if last > 1000 and sequence < last - 1000:
        return "reset", sequence
    return "out_of_order", last


def itp_intake(stats, data: bytes, struct, *, finite: bool = False):
    """One ITP datagram through the checks both ends make first, counting each refusal in ``stats``: its
    length (``struct.unpack``), its checksum and (``finite``: the surgeon's packets carry poses) finite
    values. The packet, or None."""
    try:
        packet = struct.unpack(data)
    except ValueError:
        stats.bump("rejected_length")
        return None
    if not packet.checksum_ok():
        stats.bump("rejected_checksum")
        return None
    if finite and not packet.finite():
        stats.bump("rejected_non_finite")
        return None
    return packet


def itp_sequence(stats, last: int, sequence: int) -> tuple[bool, int]:
    """Whether a checked ITP packet's ``sequence`` is taken after ``last`` (a gap is counted and taken; a
    duplicate, a restart and an out-of-order packet are counted and dropped), and the new last."""
    verdict, last = itp_check(last, sequence)
    if verdict not in ("accept", "gap"):
        stats.bump({"duplicate": "dropped_duplicate", "reset": "peer_restarts"}.get(verdict,
                   "dropped_out_of_order"))  # fmt: skip
        return False, last
    if verdict == "gap":
        stats.bump("gaps")
    return True, last
