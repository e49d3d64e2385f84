"""The viewer's websocket refuses pages from foreign origins (a real viser server, a real websocket)."""

from __future__ import annotations

import pytest
import viser
import websockets.exceptions
import websockets.sync.client

from console.ui.origin import OriginPolicy, gated_viser_server, is_loopback, normalize_origin

SUBPROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture(scope="module")
def server():
    policy = OriginPolicy("127.0.0.1", ["https://console.lab.example"])
    srv = gated_viser_server(policy, host="127.0.0.1", port=0, verbose=False)
    yield srv, policy
    srv.stop()


def handshake(port: int, origin: str | None):
    return websockets.sync.client.connect(
        f"ws://127.0.0.1:{port}", origin=origin, subprotocols=[SUBPROTOCOL], open_timeout=5, proxy=None
    )


@pytest.mark.parametrize(
    "origin",
    ["http://evil.example", "http://evil.example:{port}", "http://127.0.0.1:1", "null", "file://", "x"],
)
def test_a_foreign_origin_gets_no_websocket(server, origin):
    srv, policy = server
    port = srv.get_port()
    before = policy.refused
    with pytest.raises(websockets.exceptions.InvalidStatus) as info:
        handshake(port, origin.format(port=port))
    assert info.value.response.status_code == 403
    assert policy.refused == before + 1
    assert len(srv.get_clients()) == 0


@pytest.mark.parametrize("name", ["127.0.0.1", "localhost", "[::1]"])
def test_the_viewers_own_origin_connects(server, name):
    srv, _ = server
    port = srv.get_port()
    with handshake(port, f"http://{name}:{port}") as ws:
        assert ws.subprotocol == SUBPROTOCOL


def test_an_allowed_origin_and_a_non_browser_client_connect(server):
    srv, _ = server
    with handshake(srv.get_port(), "https://console.lab.example") as ws:
        assert ws.subprotocol == SUBPROTOCOL
    with handshake(srv.get_port(), None) as ws:  # no Origin: not a browser page
        assert ws.subprotocol == SUBPROTOCOL


def test_the_page_itself_is_still_served(server):
    import httpx

    srv, _ = server
    r = httpx.get(f"http://127.0.0.1:{srv.get_port()}/", headers={"Origin": "http://evil.example"})
    assert r.status_code == 200 and "<html" in r.text.lower()


def test_origins_are_normalized_and_bad_ones_refused():
    assert normalize_origin("HTTP://Console.Example:80/") == "http://console.example"
    assert normalize_origin("https://h:8443") == "https://h:8443"
    for bad in ("ftp://h", "http://", "http://h/path", "h:80", "http://h:99999"):
        with pytest.raises(ValueError):
            normalize_origin(bad)
    assert is_loopback("127.0.0.2") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.0.0.1")
