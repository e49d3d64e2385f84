"""The REST e-stop is handed to the loop as its packet arrives, ahead of the requests the server has queued;
the route then answers as before. Only a whole, authorised, valid e-stop request is taken early."""

from __future__ import annotations

import json
import socket
import time

import pytest
from api_fake_world import TOKEN

from console.api import ApiServer
from console.api.estop_first import estop_in_packet
from console.sim.commands import EStop


def _packet(body: bytes | None = b'{"reason": "bleeding"}', token: str = TOKEN, path: str = "/api/estop"):
    head = f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {token}\r\n"
    if body is not None:
        head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
    return (head + "\r\n").encode() + (body or b"")


def test_a_whole_authorised_estop_packet_is_recognised():
    assert estop_in_packet(_packet(), TOKEN) == EStop("bleeding")
    assert estop_in_packet(_packet(None), TOKEN) == EStop("e-stop from the REST API")
    assert estop_in_packet(_packet(b""), TOKEN) == EStop("e-stop from the REST API")


@pytest.mark.parametrize(
    "packet",
    [
        _packet(token="wrong-token"),
        _packet(path="/api/estopx"),
        _packet(path="/api/reset"),
        _packet(json.dumps({"reason": "x" * 201}).encode()),  # the schema's limit: the route says 422
        _packet(b'{"reason": 3}'),
        _packet(b'{"reason": "cut'),  # not JSON
        _packet().replace(b"Authorization: Bearer", b"X-Authorization: Bearer"),
        b"GET /api/estop HTTP/1.1\r\n\r\n",
        _packet(b" " * 5000),
        _packet(b"   "),  # whitespace is no JSON: the route says 422
        _packet().replace(b"Host:", b"Authorization: Bearer wrong\r\nHost:"),  # two tokens, the first wrong
        _packet().replace(b"application/json", b"text/plain"),
        _packet().replace(b"HTTP/1.1", b"HTTP/9.9"),
        _packet().replace(b"Host:", b"Host :"),
        _packet().replace(b"Host:", b"Content-Length: 3\r\nHost:"),
        _packet().replace(b"Host:", b"NoColonHere\r\nHost:"),
        _packet().replace(b"127.0.0.1", b"127.0\x01.0.1"),
        _packet().replace(b"Host:", b"Upgrade: websocket\r\nHost:"),
        _packet().replace(b"Host:", b"Transfer-Encoding: chunked\r\nHost:"),
        _packet() + b"GET /api/state HTTP/1.1\r\n\r\n",  # pipelined: the route takes both
        _packet(path="/api/estop?x=1"),
    ],
)
def test_anything_else_is_left_to_the_route(packet):
    assert estop_in_packet(packet, TOKEN) is None


def test_a_users_token_takes_the_early_path_signed_with_who_pressed():
    from console.api.estop_first import _actor
    from console.auth.roles import Actor
    from console.auth.signin import Authenticator
    from console.auth.users import Users
    from console.sim.commands import Signed

    users, olga = Users().add("olga", "observer", None)
    auth = Authenticator(TOKEN, users)
    who = lambda header: _actor(auth, header)  # noqa: E731 (as for_app gives it)
    assert estop_in_packet(_packet(token=olga), who) == Signed(
        Actor("olga", "observer", "rest"), EStop("bleeding")
    )
    assert estop_in_packet(_packet(), who) == EStop("bleeding")  # the console's own: as the console's
    assert estop_in_packet(_packet(token="nobody-has-this"), who) is None  # left to the route: a 401


def test_a_request_not_all_there_yet_is_incomplete():
    from console.api.estop_first import INCOMPLETE

    assert estop_in_packet(_packet()[:-5], TOKEN) is INCOMPLETE  # the body is still coming
    assert estop_in_packet(_packet()[:40], TOKEN) is INCOMPLETE  # the headers are


def _post(port: int, packet: bytes, split: bool = False) -> tuple[int, bytes]:
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as s:
        if split:  # headers and body in two writes, as requests and httpx send them
            head, _, body = packet.partition(b"\r\n\r\n")
            s.sendall(head + b"\r\n\r\n")
            time.sleep(0.05)
            s.sendall(body)
        else:
            s.sendall(packet)
        data = b""
        while b"\r\n\r\n" not in data:
            data += s.recv(65536)
        head, _, body = data.partition(b"\r\n\r\n")
        lines = head.split(b"\r\n")
        length = int(next(ln.split(b":")[1] for ln in lines if ln.lower().startswith(b"content-length")))
        while len(body) < length:
            body += s.recv(65536)
        return int(head[9:12]), body


def test_over_http_the_loop_gets_the_estop_from_the_packet_and_the_route_answers(app, loop):
    sent: list = []
    real_send = loop.send
    loop.send = lambda command: (sent.append(command), real_send(command))[1]
    with ApiServer(app, port=0) as server:
        status, body = _post(server.port, _packet())
        assert status == 200 and json.loads(body)["mode"] == "estop"
        assert sent == [EStop("bleeding")]  # early, from the packet; the route's own press goes through call
        sent.clear()
        status, _ = _post(server.port, _packet(token="wrong"))
        assert status == 401 and sent == []
        status, _ = _post(server.port, _packet(json.dumps({"reason": "x" * 201}).encode()))
        assert status == 422 and sent == []  # a refused request stopped nothing
        status, _ = _post(server.port, _packet(b'{"reason": "split"}'), split=True)
        assert status == 200 and sent == [EStop("split")]  # the body's packet completed it
        sent.clear()
        status, _ = _post(server.port, _packet(b'{"reason": "\\ud800"}'))
        assert status == 422 and sent == []  # a lone surrogate: refused cleanly, nothing stopped


def test_the_world_logs_one_estop_for_the_early_and_the_routes_press():
    from console.sim.world import World

    w = World()
    assert w.handle(EStop("bleeding")) == {"mode": "estop"}
    assert w.handle(EStop("bleeding")) == {"mode": "estop"}  # before the tick took the first
    w.step()
    assert w.handle(EStop("bleeding")) == {"mode": "estop"}  # latched
    presses = [e for e in w.events.latest(10) if e.message.startswith("e-stop requested")]
    assert len(presses) == 1


def test_a_press_between_a_reset_and_the_next_tick_stands_and_is_logged():
    """Two sources (a script and the panel): a reset, then an e-stop before the tick takes the reset: the
    robot stays stopped, and the press is in the log."""
    from console.sim import commands as cmd
    from console.sim.world import World

    w = World()
    w.step()
    w.handle(EStop("first"))
    w.step()
    w.handle(cmd.Reset(home=False))
    assert w.handle(EStop("second")) == {"mode": "estop"}
    w.step()
    w.step()
    assert w.mode == "estop"
    assert "e-stop requested: second" in [e.message for e in w.events.latest(10)]
