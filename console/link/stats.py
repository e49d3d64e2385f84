"""Link statistics, measured continuously: round-trip time, loss, and a counter for every drop and rejection.

Round trip: each command carries its send time; the device echoes it in the telemetry that answers it, so
the round trip is measured on the console's own clock (no clock synchronisation, as NTP does). The arrival
time is the kernel's receive time stamp where available, so the loop's poll period is not counted.

Loss, over the last second: for a request/response link the fraction of commands (older than the grace
period) that no telemetry answered; for the receive side the fraction of sequence numbers that never came.

This is the real link's health, separate from the communication delay the console simulates (``delay_ms``).
"""

from __future__ import annotations

import numpy as np

#: Commands younger than this are still in flight: not counted as lost yet.
LOSS_GRACE_NS = 50_000_000
#: Window of the loss fraction and of the round-trip percentiles.
WINDOW_NS = 1_000_000_000
#: Ring sizes: more than one second of 1 kHz traffic.
RING = 2048

COUNTERS = (
    "tx",
    "tx_errors",
    "rx",
    "rejected_truncated",
    "rejected_magic",
    "rejected_version",
    "rejected_length",
    "rejected_crc",
    "rejected_type",
    "rejected_non_finite",
    "rejected_state",
    "rejected_checksum",
    "rejected_foreign",
    "rejected_session",
    "rejected_auth",
    "dropped_duplicate",
    "dropped_out_of_order",
    "dropped_late",
    "dropped_far_ahead",
    "gaps",
    "peer_restarts",
    "watchdog_trips",
)


class LinkStats:
    def __init__(self) -> None:
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._sent_seq = np.zeros(RING, dtype=np.int64) - 1
        self._sent_t = np.zeros(RING, dtype=np.int64)
        self._acked = np.zeros(RING, dtype=bool)
        self._rtt_t = np.zeros(RING, dtype=np.int64)
        self._rtt_ns = np.zeros(RING, dtype=np.int64)
        self._n_rtt = 0
        self._rx_seq = np.zeros(RING, dtype=np.int64)
        self._rx_t = np.zeros(RING, dtype=np.int64)
        self._n_rx = 0

    def bump(self, name: str, n: int = 1) -> None:
        self.counters[name] += n

    # request/response ---------------------------------------------------------------------------------
    def on_send(self, sequence: int, t_ns: int) -> None:
        i = sequence % RING
        self._sent_seq[i], self._sent_t[i], self._acked[i] = sequence, t_ns, False
        self.counters["tx"] += 1

    def sent_time_ns(self, sequence: int) -> int:
        """When command ``sequence`` was sent (``time.time_ns``), 0 if it is no longer in the ring."""
        i = sequence % RING
        return int(self._sent_t[i]) if self._sent_seq[i] == sequence else 0

    def on_reply(self, ack: int, t_echo_ns: int, t_rx_ns: int) -> float | None:
        """Telemetry answered command ``ack`` sent at ``t_echo_ns``: the round trip (s), if valid."""
        i = ack % RING
        if self._sent_seq[i] == ack:
            self._acked[i] = True
        rtt = t_rx_ns - t_echo_ns
        if t_echo_ns == 0 or not 0 <= rtt < WINDOW_NS:
            return None  # no echo, or a clock step: not a round trip
        j = self._n_rtt % RING
        self._rtt_t[j], self._rtt_ns[j] = t_rx_ns, rtt
        self._n_rtt += 1
        return rtt * 1e-9

    # receive side -------------------------------------------------------------------------------------
    def on_receive(self, sequence: int, t_ns: int) -> None:
        j = self._n_rx % RING
        self._rx_seq[j], self._rx_t[j] = sequence, t_ns
        self._n_rx += 1
        self.counters["rx"] += 1

    def restart_receive(self) -> None:
        """A new peer session numbers from scratch: forget the old sequence numbers."""
        self._n_rx = 0

    def rtt_samples_ms(self) -> np.ndarray:
        """The last (up to 2048) round trips, ms, oldest first."""
        n = min(self._n_rtt, RING)
        start = self._n_rtt % RING if self._n_rtt > RING else 0
        return np.roll(self._rtt_ns[:n], -start) * 1e-6

    def rtt_percentiles_ms(self, now_ns: int) -> tuple[float | None, float | None, float | None]:
        n = min(self._n_rtt, RING)
        if n == 0:
            return None, None, None
        t, r = self._rtt_t[:n], self._rtt_ns[:n]
        r = r[t > now_ns - WINDOW_NS]
        if r.size == 0:
            return None, None, None
        p50, p99 = np.percentile(r, [50, 99])
        return float(p50) * 1e-6, float(p99) * 1e-6, float(r.max()) * 1e-6

    def round_trip_loss(self, now_ns: int) -> float | None:
        t = self._sent_t
        mask = (self._sent_seq >= 0) & (t > now_ns - WINDOW_NS - LOSS_GRACE_NS) & (t < now_ns - LOSS_GRACE_NS)
        n = int(mask.sum())
        return None if n == 0 else 1.0 - float(self._acked[mask].sum()) / n

    def receive_loss(self, now_ns: int) -> float | None:
        n = min(self._n_rx, RING)
        if n < 2:
            return None
        keep = self._rx_t[:n] > now_ns - WINDOW_NS
        seqs = self._rx_seq[:n][keep]
        if seqs.size < 2:
            return None
        span = int(seqs.max() - seqs.min()) + 1
        return max(0.0, 1.0 - seqs.size / span)

    def summary(self, now_ns: int, round_trip: bool = True) -> dict:
        p50, p99, worst = self.rtt_percentiles_ms(now_ns) if round_trip else (None, None, None)
        rx_loss = self.receive_loss(now_ns)
        loss = self.round_trip_loss(now_ns) if round_trip else rx_loss
        return {
            "rtt_ms_p50": p50,
            "rtt_ms_p99": p99,
            "rtt_ms_max": worst,
            "loss": loss,
            "rx_loss": rx_loss,
            "counters": dict(self.counters),
        }
