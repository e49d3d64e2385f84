"""Malformed, replayed, duplicated and reordered datagrams leave the loop running and the robot following.

A fault-injecting proxy sits between the console (a World stepping in real time) and the emulated slave
(its own process). It forwards all traffic and injects, toward both ends, a bounded number of bad
datagrams: random bytes, truncations, flipped CRCs, wrong versions, replays of old sequence numbers,
duplicates, swapped pairs and forged sequence numbers far ahead. A third socket sprays the console's port
from a foreign address. Loopback only.
"""

from __future__ import annotations

import random
import select
import socket
import struct
import threading
import zlib
from collections import Counter, deque

import numpy as np

from console.link import wire
from console.worlds import console_world as World
from tests.link.peers import Emulator, step_realtime, tip, udp_port, without_flaps

MAX_INJECTED = 3000
KINDS = ("random", "truncated", "bad_crc", "wrong_version", "replay", "duplicate", "swap", "far_ahead")


def _far_ahead(data: bytes) -> bytes:
    """The datagram with its sequence number 2^31 - 1 ahead, CRC made good: a forgery that, taken, would
    make every genuine datagram after it look late."""
    (seq,) = struct.unpack_from("<I", data, 8)
    body = data[:8] + struct.pack("<I", (seq + (1 << 31) - 1) & 0xFFFFFFFF) + data[12:-4]
    return body + struct.pack("<I", zlib.crc32(body))


def _wrong_version(data: bytes) -> bytes:
    body = data[:2] + bytes([wire.VERSION + 1]) + data[3:-4]
    return body + struct.pack("<I", zlib.crc32(body))


class FaultyProxy(threading.Thread):
    def __init__(self, emulator_port: int, seed: int = 1):
        super().__init__(daemon=True)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.emulator = ("127.0.0.1", emulator_port)
        self.console = None
        self.rng = random.Random(seed)
        self.history: deque[bytes] = deque(maxlen=200)
        self.injected: Counter = Counter()
        self.forwarded = 0
        self.held: bytes | None = None
        self.stop = threading.Event()

    @property
    def port(self) -> int:
        return self.front.getsockname()[1]

    def _junk(self, data: bytes) -> list[bytes]:
        """Bad datagrams to send alongside ``data`` (which itself is forwarded unless swapped)."""
        if sum(self.injected.values()) >= MAX_INJECTED or self.rng.random() > 0.3:
            return []
        kind = self.rng.choice(KINDS)
        self.injected[kind] += 1
        if kind == "random":
            return [self.rng.randbytes(self.rng.randrange(0, 300))]
        if kind == "truncated":
            return [data[: self.rng.randrange(0, len(data))]]
        if kind == "bad_crc":
            i = self.rng.randrange(len(data))
            return [data[:i] + bytes([data[i] ^ (1 << self.rng.randrange(8))]) + data[i + 1 :]]
        if kind == "wrong_version":
            return [_wrong_version(data)]
        if kind == "replay" and len(self.history) > 100:
            return [self.history[self.rng.randrange(0, 100)]]  # 100..200 datagrams old
        if kind == "duplicate":
            return [data]
        if kind == "far_ahead" and len(data) >= wire.OVERHEAD:
            return [_far_ahead(data)]
        return []

    def run(self) -> None:
        while not self.stop.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.01)
            for sock in ready:
                data, src = sock.recvfrom(4096)
                if sock is self.front:
                    self.console = src
                    out, to, via = data, self.emulator, self.back
                else:
                    if self.console is None:
                        continue
                    out, to, via = data, self.console, self.front
                    self.history.append(data)
                junk = self._junk(data)
                swap = sum(self.injected.values()) < MAX_INJECTED and self.rng.random() < 0.05
                if to == self.console and swap and self.held is None:
                    self.held = out  # swap: this one goes after the next
                    self.injected["swap"] += 1
                    continue
                via.sendto(out, to)
                self.forwarded += 1
                if to == self.console and self.held is not None:
                    via.sendto(self.held, to)
                    self.held = None
                for j in junk:
                    via.sendto(j, to)

    def close(self) -> None:
        self.stop.set()
        self.join(2.0)
        self.front.close()
        self.back.close()


def _proxy_main(emulator_port: int, seed: int, conn) -> None:
    """The proxy's own process: its port out, then forwarding until told to stop, then its counts out."""
    proxy = FaultyProxy(emulator_port, seed)
    proxy.start()
    conn.send(proxy.port)
    conn.poll(PROXY_LIFETIME_S)  # the stop message (or the end of a test that forgot it)
    proxy.close()
    conn.send(dict(proxy.injected))


class ProxyProcess:
    """:class:`FaultyProxy` in a process of its own, so it never waits on the world's interpreter lock: in a
    thread of the test's process it competed with the 1 kHz world, and its stalls tripped the watchdog."""

    def __init__(self, emulator_port: int, seed: int = 1):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_proxy_main, args=(emulator_port, seed, child), daemon=True)
        self._proc.start()
        if not self._conn.poll(30.0):
            self._proc.kill()
            raise RuntimeError("the proxy process did not start")
        self.port = self._conn.recv()
        self.injected: Counter = Counter()

    def close(self) -> None:
        if self._proc.is_alive():
            self._conn.send("stop")
            if self._conn.poll(5.0):
                self.injected = Counter(self._conn.recv())
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()


#: Longest a proxy process lives (s): a test that never stops it does not leave it behind for long.
PROXY_LIFETIME_S = 120.0
#: Fresh-process repetitions of the fuzzed run while the watchdog tripped (the link must be steady for the
#: run to say anything about the fuzzed datagrams).
FUZZ_ATTEMPTS = 4


def _fuzzed_run():
    port = udp_port()
    with Emulator("--role", "slave", "--port", port, "--realtime", "--stats", "--stats-every-s", "60") as emu:
        proxy = ProxyProcess(port)
        w = World(slave_link=f"udp://127.0.0.1:{proxy.port}")
        spray = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = random.Random(2)
        try:
            local = w.link_health()["slave"]["local"].split(":")
            home = tip(w)
            w.set_target(w.master.position_m + np.array([0.01, 0.0, -0.01]))

            def foreign(i):
                if i % 10 == 0:  # 10 % of ticks: junk from an address that is not the device's
                    spray.sendto(rng.randbytes(rng.randrange(1, 200)), (local[0], int(local[1])))

            step_realtime(w, 2.0, foreign)
            health = w.link_health()
        finally:
            w.close()
            proxy.close()
            spray.close()
        code, out, _err = emu.stop()
    result = (w, health, home, proxy, code, emu.last_stats(out))
    return result, health["slave"]["counters"]["watchdog_trips"]


def test_fuzzed_link_leaves_the_loop_running_and_following():
    # A run whose link flapped (the machine stalled one of the three processes) says nothing about the
    # fuzzed datagrams, so such runs are repeated.
    w, health, home, proxy, code, stats = without_flaps(_fuzzed_run, attempts=FUZZ_ATTEMPTS)
    c = health["slave"]["counters"]
    assert sum(proxy.injected.values()) > 300, proxy.injected
    kinds = ("crc", "version", "truncated", "magic", "foreign")
    for name in (*(f"rejected_{k}" for k in kinds), "dropped_duplicate"):
        assert c[name] > 0, (name, c)
    assert c["dropped_out_of_order"] + c["dropped_late"] > 0, c
    assert health["status"] == "ok"
    # None of it reached the robot: it followed the operator as without faults.
    assert w.mode == "following", [e.kind for e in w.events.latest(8)]
    assert np.linalg.norm(tip(w) - home) > 0.003
    # The emulator saw junk too, rejected it, and kept answering.
    assert code == 0 and stats["rejected"] + stats["dropped"] > 50 and stats["tx"] > 1500, stats
