"""The uvicorn server thread: real HTTP on loopback, clean stop, and a busy port is a clear error."""

from __future__ import annotations

import socket

import httpx
import pytest
from api_fake_world import AUTH

from console.api import ApiServer, PortInUseError


def test_serves_over_http_and_frees_the_port_on_stop(app):
    server = ApiServer(app, "127.0.0.1", 0).start()
    port = server.port
    try:
        assert server.url == f"http://127.0.0.1:{port}"
        assert httpx.get(f"{server.url}/api/health").json()["status"] == "ok"
        assert httpx.get(f"{server.url}/api/state", headers=AUTH).status_code == 200
        assert httpx.get(f"{server.url}/api/state").status_code == 401
    finally:
        server.stop()
    with socket.socket() as s:  # free again (TIME_WAIT aside)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))


def test_a_busy_port_is_a_clear_error(app):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"127.0.0.1:{port} is already in use"):
            ApiServer(app, "127.0.0.1", port).start()


def test_context_manager(app):
    with ApiServer(app, port=0) as server:
        assert httpx.get(f"{server.url}/").status_code == 200


def test_the_bound_socket_is_tcp_so_connections_get_nodelay():
    # asyncio sets TCP_NODELAY on accepted connections only for IPPROTO_TCP listeners; without it every
    # keep-alive request waits ~40 ms on Nagle and delayed ACKs.
    from console.api.server import bind

    sock = bind("127.0.0.1", 0)
    try:
        assert sock.proto == socket.IPPROTO_TCP
    finally:
        sock.close()


def test_keep_alive_requests_do_not_wait_on_nagle(app):
    with ApiServer(app, port=0) as server, httpx.Client(base_url=server.url) as c:
        c.get("/api/health")
        times = []
        for _ in range(15):
            r = c.get("/api/health")
            times.append(r.elapsed.total_seconds())
        assert sorted(times)[len(times) // 2] < 0.030


def test_the_server_thread_yields_to_the_loop_but_its_process_does_not(app):
    import os

    from console.api.server import SERVER_NICE

    base = os.getpriority(os.PRIO_PROCESS, 0)
    with ApiServer(app, port=0) as server:
        nice = os.getpriority(os.PRIO_PROCESS, server._thread.native_id)
        assert nice == min(19, base + SERVER_NICE)
        assert os.getpriority(os.PRIO_PROCESS, 0) == base  # the loop is spawned from here, at full priority


def test_freezing_moves_the_objects_alive_now_out_of_the_collector():
    """``serve`` freezes once started (a full collection stalled every client 20-40 ms under load)."""
    import gc

    from console.api.server import freeze_startup_objects

    held = [[] for _ in range(100)]  # tracked objects that exist before the freeze
    before = gc.get_freeze_count()
    try:
        freeze_startup_objects()
        assert gc.get_freeze_count() >= before + len(held)
    finally:
        gc.unfreeze()


def test_the_server_itself_freezes_nothing(app):
    """A library server must not pin its caller's objects in memory (a test's apps, for one)."""
    import gc

    gc.unfreeze()
    with ApiServer(app, "127.0.0.1", 0):
        assert gc.get_freeze_count() == 0
