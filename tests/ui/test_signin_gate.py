"""The viewer's sign-in gate over real sockets: the page is a form and the websocket is refused until a
session; the token address and the sign-out; --open-viewing lets a stranger watch as an observer; each
browser's commands go signed with who it is."""

from __future__ import annotations

import asyncio

import httpx
import pytest
import websockets

from console.auth.roles import Actor
from console.auth.signin import Authenticator
from console.auth.users import Users
from console.sim.commands import Signed, TakeLease
from console.ui.control_lease import Signer, drive_refusal, may_drive
from console.ui.origin import OriginPolicy, gated_viser_server
from console.ui.signin_gate import SignInGate, signin_page

TOKEN = "the-console-token"


@pytest.fixture
def gate_server():
    users, _ = Users().add("otto", "operator", "correct horse battery")
    auth = Authenticator(TOKEN, users)
    gate = SignInGate(auth, 0, 8000)
    server = gated_viser_server(OriginPolicy("127.0.0.1"), gate, host="127.0.0.1", port=0, verbose=False)
    gate.set_port(server.get_port())
    yield server, gate, auth
    server.stop()


def _url(server) -> str:
    return f"http://127.0.0.1:{server.get_port()}"


async def _handshake(server, cookie: str | None) -> int:
    headers = {"Origin": _url(server)} | ({"Cookie": cookie} if cookie else {})
    import viser

    try:
        async with websockets.connect(
            f"ws://127.0.0.1:{server.get_port()}", additional_headers=headers,
            subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")],
        ):  # fmt: skip
            return 101
    except websockets.InvalidStatus as exc:
        return exc.response.status_code


def test_a_stranger_gets_the_form_and_no_websocket(gate_server):
    server, gate, _auth = gate_server
    page = httpx.get(_url(server) + "/")
    assert page.status_code == 200 and 'action="http://127.0.0.1:8000/api/session"' in page.text
    assert page.headers["content-type"].startswith("text/html") and "viser" not in page.text.lower()
    assert asyncio.run(_handshake(server, None)) == 401
    assert gate.refused == 1


def test_the_token_address_signs_in_and_the_cookie_opens_the_websocket(gate_server):
    server, gate, auth = gate_server
    r = httpx.get(_url(server) + f"/?token={TOKEN}", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/"
    cookie = r.headers["set-cookie"].split(";")[0]
    assert cookie.startswith(gate.cookie_name + "=") and "HttpOnly" in r.headers["set-cookie"]
    assert auth.session(cookie.split("=", 1)[1]).role == "instructor"
    page = httpx.get(_url(server) + "/", headers={"Cookie": cookie})
    assert page.status_code == 200 and "Sign in" not in page.text  # viser's own page now
    assert asyncio.run(_handshake(server, cookie)) == 101
    out = httpx.get(_url(server) + "/signout", headers={"Cookie": cookie}, follow_redirects=False)
    assert out.status_code == 303 and "Max-Age=0" in out.headers["set-cookie"]
    assert asyncio.run(_handshake(server, cookie)) == 401  # the session is gone


def test_a_wrong_token_is_the_form_again_with_the_reason(gate_server):
    server, _gate, auth = gate_server
    r = httpx.get(_url(server) + "/?token=nope", follow_redirects=False)
    assert r.status_code == 200 and "wrong user, passphrase or token" in r.text
    assert auth.failures == 1


def test_open_viewing_lets_a_stranger_watch_and_still_reach_the_form(gate_server):
    server, _gate, auth = gate_server
    auth.open_viewing = True
    page = httpx.get(_url(server) + "/")
    assert page.status_code == 200 and "/api/session" not in page.text  # the console itself
    assert asyncio.run(_handshake(server, None)) == 101
    form = httpx.get(_url(server) + "/signin")  # the guest's way to sign in
    assert form.status_code == 200 and 'action="http://127.0.0.1:8000/api/session"' in form.text
    again = httpx.get(_url(server) + "/?signin_error=wrong+user")  # a failed sign-in: the form, and why
    assert "/api/session" in again.text and "wrong user" in again.text


def test_a_guest_may_do_nothing_not_even_the_e_stop():
    from console.sim import lease
    from console.sim.commands import EStop
    from console.sim.world import World
    from console.ui.signin_gate import GUEST

    world = World()
    with pytest.raises(PermissionError, match="needs the observer role"):
        lease.handle(world, GUEST, EStop("a guest's press"))
    assert world.mode != "estop" and not world.estop_requested
    assert drive_refusal(GUEST, None) == "Guests watch: sign in first."


def test_the_form_escapes_what_it_shows():
    page = signin_page('http://x"><script>alert(1)', "<b>bad</b>")
    assert "<script>alert" not in page and "&lt;b&gt;bad&lt;/b&gt;" in page and "&quot;&gt;&lt;script" in page


def test_commands_are_signed_with_the_browser_and_who_may_drive():
    signer = Signer(server=None, enabled=False)  # type: ignore[arg-type]
    assert signer.sign(TakeLease(), 3) == TakeLease()  # not signing in: as it is
    signer.enabled = True
    signer.actors[3] = Actor("otto", "operator", "browser #3", 3)
    signed = signer.sign(TakeLease(), 3)
    assert isinstance(signed, Signed) and signed.actor.user == "otto"
    assert signer.sign(TakeLease(), None) == TakeLease()  # the console's own
    unknown = signer.sign(TakeLease(), 9)
    assert isinstance(unknown, Signed) and unknown.actor.role == "observer"  # unknown: may only watch
    otto = signer.actors[3]
    assert not may_drive(otto, None)  # an operator takes the lease first
    assert may_drive(Actor("ina", "instructor", "browser #4", 4), None)
    assert may_drive(otto, {"user": "otto", "via": "browser #3"})
    assert not may_drive(otto, {"user": "otto", "via": "rest"})
    assert may_drive(None, None)


def test_the_driving_controls_say_why_a_browser_may_not_drive():
    otto = Actor("otto", "operator", "browser #3", 3)
    ina = Actor("ina", "instructor", "browser #4", 4)
    olga = Actor("olga", "observer", "browser #5", 5)
    held_by_otto = {"user": "otto", "role": "operator", "via": "browser #3"}
    held_by_ina = {"user": "ina", "role": "instructor", "via": "browser #4"}
    assert drive_refusal(otto, held_by_otto) is None
    assert drive_refusal(ina, None) is None  # an instructor drives while nobody holds the lease
    assert drive_refusal(otto, None) == "Take control to drive."
    assert "ina has control" in drive_refusal(otto, held_by_ina)
    assert "take over" in drive_refusal(ina, held_by_otto)
    for lease in (None, held_by_otto):
        assert "operator role" in drive_refusal(olga, lease)
