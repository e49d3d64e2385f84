"""Benchmark rows for the REST API: many scripts at once against a live server.

50 clients, each sending 100 requests back to back over one keep-alive connection, mixing
``GET /api/state`` with ``PATCH /api/config``, against uvicorn on loopback with the real loop process behind
it. The clients run in a separate process on raw sockets, so the numbers are the server's (and the loop
shares the machine with both, as it does when scripts drive the console). One load run feeds every row.

Each client first connects and sends one untimed GET; the 100 timed requests start when all 50 have had
that answer. So the latency rows are those of scripts polling on open connections, and the cost of 50
scripts connecting at the same moment (the server accepts them one by one) is a row of its own.
"""

from __future__ import annotations

import asyncio
import functools
import json
import multiprocessing as mp
import threading
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import uvloop

from console.bench import row

CLIENTS = 50
REQUESTS_PER_CLIENT = 100
#: Every this many requests a client sends a PATCH instead of a GET (1 in 5).
PATCH_EVERY = 5
#: The whole run, and so each client, is bounded by this (s): a stalled request is an error, not a hang.
RUN_TIMEOUT_S = 120.0
#: The loop's rate is sampled this often during the run (s).
RATE_SAMPLE_S = 0.05
TOKEN = "bench-token-0123456789abcdef"


def _request(method: str, path: str, body: bytes = b"") -> bytes:
    head = (
        f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {TOKEN}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
    )
    return head.encode() + body


async def _client(port: int, index: int, n: int, out: dict, start: asyncio.Barrier) -> None:
    """Connect and send one untimed GET (the warm-up), wait for all clients to be there, then time ``n``
    requests. The warm-up's time, connection included, is kept apart under ``connect``.

    The requests are built before the clock starts, and one deadline covers the whole client (a per-request
    ``wait_for`` costs a task each): the load generator shares the two cores with the server it measures,
    so it takes as little of them as it can (about 20 us a request).
    """
    get = _request("GET", "/api/state")
    # A harmless live change: tissue stiffness toggles between two values in range.
    patches = [
        _request("PATCH", "/api/config", json.dumps({"tissue": {"stiffness_n_per_m": k}}).encode())
        for k in (500.0, 510.0)
    ]
    state, patch, errors = out["state"], out["patch"], out["errors"]
    clock = time.perf_counter
    writer = None
    waited = False
    try:
        async with asyncio.timeout(RUN_TIMEOUT_S):
            t0 = clock()
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            writer.write(get)
            status = await _read_response(reader)
            out["connect"].append(clock() - t0)
            if status != 200:
                errors.append(status)
            waited = True
            await start.wait()
            for i in range(n):
                is_patch = i % PATCH_EVERY == PATCH_EVERY - 1
                req = patches[(index + i) % 2] if is_patch else get
                t0 = clock()
                writer.write(req)
                status = await _read_response(reader)
                (patch if is_patch else state).append(clock() - t0)
                if status != 200:
                    errors.append(status)
    except Exception as exc:  # counted, never raised: the row reports errors
        errors.append(f"{type(exc).__name__}: {exc}")
        if not waited:  # the others must not wait for a client that never arrives
            await start.wait()
    finally:
        if writer is not None:
            writer.close()


async def _read_response(reader: asyncio.StreamReader) -> int:
    """Read one response; its status code."""
    head = await reader.readuntil(b"\r\n\r\n")
    at = head.lower().find(b"\r\ncontent-length:")
    if at < 0:  # a chunked or close-delimited body: the next response could not be found
        raise ValueError(f"a response without Content-Length: {head[:80]!r}")
    await reader.readexactly(int(head[at + 17 : head.index(b"\r\n", at + 2)]))
    return int(head[9:12])


def run_clients(port: int, clients: int = CLIENTS, requests: int = REQUESTS_PER_CLIENT) -> dict:
    """The client side (runs in its own process): latencies (s) per kind and the errors seen."""
    out: dict = {"state": [], "patch": [], "errors": [], "connect": []}

    async def main():
        start = asyncio.Barrier(clients + 1)
        tasks = asyncio.gather(*(_client(port, k, requests, out, start) for k in range(clients)))
        await asyncio.wait_for(start.wait(), RUN_TIMEOUT_S)
        t0 = time.perf_counter()
        await tasks
        out["wall_s"] = time.perf_counter() - t0

    # uvloop, as the server uses: the load generator's own event loop costs half of asyncio's per request,
    # so more of the machine's two cores are left to the server being measured.
    uvloop.run(main())
    return out


#: During the load an operator presses the REST e-stop this often (s), and resets it after each answer.
ESTOP_EVERY_S = 0.05


def _press_estops(port: int, stop: threading.Event, out: list, loop_heard: list) -> None:
    """POST /api/estop (then /api/reset) on one keep-alive connection until ``stop``: per press, the time
    to the answer and the time until the e-stop was handed to the loop (``loop_heard``, set by the send)."""
    import socket

    with socket.create_connection(("127.0.0.1", port), timeout=10.0) as sock:
        reader = sock.makefile("rb")

        def ask(path: str, body: dict) -> int:
            sock.sendall(_request("POST", path, json.dumps(body).encode()))
            head = b""
            while not head.endswith(b"\r\n\r\n"):
                line = reader.readline()
                if not line:
                    raise ConnectionError("the server closed the connection")
                head += line
            at = head.lower().find(b"\r\ncontent-length:")
            reader.read(int(head[at + 17 : head.index(b"\r\n", at + 2)]))
            return int(head[9:12])

        while not stop.is_set():
            loop_heard.clear()
            t0 = time.perf_counter()
            status = ask("/api/estop", {"reason": "bench"})
            answered = time.perf_counter() - t0
            heard = loop_heard[0] - t0 if loop_heard else float("nan")
            out.append((answered, heard, status))
            ask("/api/reset", {"home": False})
            time.sleep(ESTOP_EVERY_S)


@functools.cache
def load_run() -> dict:
    """Start the loop, the API on a free loopback port and the clients; gather every number once."""
    from console.api import ApiServer, ExperimentManager, create_app
    from console.api.server import freeze_startup_objects
    from console.sim.client import LoopClient
    from console.sim.commands import EStop

    with LoopClient() as loop:
        loop_heard: list[float] = []
        send = loop.send

        def timed_send(command) -> None:  # when an e-stop is handed to the loop (the first of a press)
            if isinstance(command, EStop) and not loop_heard:
                loop_heard.append(time.perf_counter())
            send(command)

        loop.send = timed_send  # type: ignore[method-assign]
        experiments = ExperimentManager()
        app = create_app(loop, token=TOKEN, viewer_url="http://127.0.0.1:0", experiments=experiments)
        with ApiServer(app, "127.0.0.1", 0, avoid_cpu=loop.cpu) as server:
            freeze_startup_objects()  # as serve does once started; this bench process ends after its rows
            time.sleep(1.2)  # let the loop's 1 s rate window fill before sampling
            idle_hz = float(loop.snapshot()["loop"]["rate_hz"])
            rates: list[float] = []
            done = threading.Event()

            def sample():
                while not done.is_set():
                    rates.append(float(loop.snapshot()["loop"]["rate_hz"]))
                    time.sleep(RATE_SAMPLE_S)

            sampler = threading.Thread(target=sample, daemon=True)
            idle_estops: list = []
            pressing = threading.Event()
            args = (server.port, pressing, idle_estops, loop_heard)
            presser = threading.Thread(target=_press_estops, args=args)
            presser.start()
            time.sleep(1.0)
            pressing.set()
            presser.join()
            estops: list = []
            pressing = threading.Event()
            presser = threading.Thread(target=_press_estops, args=(server.port, pressing, estops, loop_heard))
            with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
                future = pool.submit(run_clients, server.port)
                sampler.start()
                presser.start()
                out = future.result(timeout=RUN_TIMEOUT_S)
            pressing.set()
            presser.join()
            time.sleep(0.2)  # one more window edge: the rate covers the last second of the load
            done.set()
            sampler.join()
        experiments.close()
    out["rates_hz"] = rates
    out["idle_hz"] = idle_hz
    out["estops"], out["idle_estops"] = estops, idle_estops
    return out


def _p99_ms(kind: str) -> float:
    return float(np.percentile(load_run()[kind], 99) * 1e3)


@row("GET /api/state p99, 50 clients x 100 mixed requests", unit="ms", op="<=", target=20.0, group="api")
def state_p99_ms() -> float:
    return _p99_ms("state")


@row("PATCH /api/config p99, same load", unit="ms", op="<=", target=50.0, group="api")
def patch_p99_ms() -> float:
    return _p99_ms("patch")


@row("connect + first GET /api/state, 50 clients at once (slowest)", unit="ms", op="<=", target=100.0,
     group="api")  # fmt: skip
def connect_max_ms() -> float:
    return float(np.max(load_run()["connect"]) * 1e3)


@row("API errors under that load", unit="requests", op="<=", target=0, group="api")
def errors() -> float:
    return float(len(load_run()["errors"]))


@row("API throughput under that load", unit="req/s", op=">=", target=1000.0, group="api")
def throughput() -> float:
    run = load_run()
    return (len(run["state"]) + len(run["patch"])) / run["wall_s"]


@row("loop rate just before the API load (1 s mean)", unit="Hz", op=">=", target=999.0, group="api")
def loop_idle_rate_hz() -> float:
    return load_run()["idle_hz"]


@row("loop rate during the API load (lowest 1 s mean)", unit="Hz", op=">=", target=999.0, group="api")
def loop_rate_hz() -> float:
    return float(min(load_run()["rates_hz"]))


def _estop_ms(which: str, column: int, stat: str) -> float:
    presses = load_run()[which]
    if not presses or any(status != 200 for *_, status in presses):
        raise RuntimeError(f"e-stop presses failed: {[p[-1] for p in presses]}")
    values = np.array([p[column] for p in presses]) * 1e3
    return float(np.max(values) if stat == "max" else np.percentile(values, 99))


@row("REST e-stop handed to the loop, idle (slowest)", unit="ms", op="<=", target=5.0, group="api")
def estop_heard_idle_ms() -> float:
    return _estop_ms("idle_estops", 1, "max")


@row("REST e-stop handed to the loop, under that load (slowest)", unit="ms", op="<=", target=20.0,
     group="api")  # fmt: skip
def estop_heard_loaded_ms() -> float:
    """From the request's first byte sent to the e-stop handed to the loop process (which takes it on its
    next tick): the server looks at each packet before queueing it (:mod:`console.api.estop_first`)."""
    return _estop_ms("estops", 1, "max")


@row("REST e-stop answered, under that load (p99)", unit="ms", op="<=", target=50.0, group="api")
def estop_answer_loaded_ms() -> float:
    return _estop_ms("estops", 0, "p99")


class _SnapshotLoop:
    """A loop stand-in that serves one real world snapshot: the handler's own cost, without the loop."""

    alive = True

    def __init__(self):
        from console.sim.world import World

        w = World()
        for _ in range(20):
            w.step()
        self.snap = w.snapshot()
        self.snap["loop"] = {"rate_hz": 1000.0, "step_p99_ms": 1.0, "compute_p99_ms": 0.3, "overruns": 0,
                             "ticks": w.tick, "scheduler": "fifo"}  # fmt: skip

    def snapshot(self) -> dict:
        return self.snap

    def send(self, command) -> None:
        pass

    def call(self, command, timeout_s: float = 2.0):
        raise RuntimeError("not used here")


@row("GET /api/state inside the app (ASGI call, no socket)", unit="us", op="<=", target=150.0, group="api")
def state_in_app_us() -> float:
    """What one poll costs the server's event loop in the app itself: routing, token check, the cached
    encoding and the response, called straight through ASGI (HTTP parsing and sockets excluded)."""
    from console.api import create_app

    app = create_app(_SnapshotLoop(), token=TOKEN, viewer_url="http://127.0.0.1:0")
    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "GET", "scheme": "http",
        "path": "/api/state", "raw_path": b"/api/state", "query_string": b"", "root_path": "",
        "headers": [(b"host", b"127.0.0.1"), (b"authorization", f"Bearer {TOKEN}".encode())],
        "client": ("127.0.0.1", 1), "server": ("127.0.0.1", 8000),
    }  # fmt: skip
    statuses: list[int] = []

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        if message["type"] == "http.response.start":
            statuses.append(message["status"])

    async def run(n: int) -> float:
        t0 = time.perf_counter()
        for _ in range(n):
            await app(dict(scope), receive, send)
        return (time.perf_counter() - t0) / n

    asyncio.run(run(200))  # warm: the first call encodes the snapshot
    best = min(asyncio.run(run(2000)) for _ in range(3))
    if set(statuses) != {200}:
        raise RuntimeError(f"GET /api/state answered {sorted(set(statuses))}")
    return best * 1e6
