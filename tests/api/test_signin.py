"""``POST /api/session`` and ``DELETE /api/session``: a passphrase or a token buys a session token; guessing
is slowed down and logged (and the right passphrase still works once the wait is over); the viewer's form is
sent back to its own page only; bad bodies are 422 and change nothing."""

from __future__ import annotations

import logging

import pytest
from api_fake_world import TOKEN, VIEWER_URL, InlineLoop
from fastapi.testclient import TestClient

from console.api import create_app
from console.auth.signin import MAX_WAIT_S, Authenticator
from console.auth.users import Users
from console.sim.world import World

PASSPHRASE = "correct horse battery"
USERS, OTTO_TOKEN = Users().add("otto", "operator", PASSPHRASE)


class Clock:
    """The Authenticator's clock, moved by hand."""

    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def signin(clock):
    """A client without a token, its app's Authenticator and the World."""
    world = World()
    auth = Authenticator(TOKEN, USERS, clock=clock)
    app = create_app(InlineLoop(world), token=TOKEN, viewer_url=VIEWER_URL, auth=auth)
    with TestClient(app) as c:
        yield c, auth, world


def test_a_hundred_wrong_passphrases_in_a_minute_are_mostly_refused_and_all_logged(signin, clock, caplog):
    client, auth, _ = signin
    answers, waits, unread = [], [], []
    with caplog.at_level(logging.WARNING, logger="console.auth"):
        for i in range(100):  # one every 0.5 s: 50 s
            r = client.post("/api/session", json={"user": "otto", "passphrase": f"guess {i:03d}"})
            answers.append(r.status_code)
            if r.status_code == 429:  # a wrong passphrase that starts a wait, or an attempt during one
                waits.append(int(r.headers["Retry-After"]))
                unread.append("try again" in r.json()["detail"])
            clock.now_s += 0.5
    assert set(answers) <= {401, 429}
    assert answers[:5] == [401] * 5  # the free failures
    limited = answers.count(429)
    assert limited >= 85, answers  # each further attempt waits twice as long: few reach the passphrase check
    assert all(1 <= w <= MAX_WAIT_S for w in waits) and max(waits) >= 16, waits
    refusals = [rec for rec in caplog.records if rec.name == "console.auth" and "refused" in rec.getMessage()]
    assert len(refusals) == 100 and auth.failures == 100
    assert sum("rate-limited" in rec.getMessage() for rec in refusals) == sum(unread) >= 80
    assert all("'otto'" in rec.getMessage() and "testclient" in rec.getMessage() for rec in refusals)
    assert not any("guess" in rec.getMessage() for rec in caplog.records)  # no passphrase in the log

    # While the wait lasts the right passphrase is refused too, without being looked at ...
    r = client.post("/api/session", json={"user": "otto", "passphrase": PASSPHRASE})
    assert r.status_code == 429, r.text
    # ... and once it is over it works.
    clock.now_s += int(r.headers["Retry-After"])
    r = client.post("/api/session", json={"user": "otto", "passphrase": PASSPHRASE})
    assert r.status_code == 200, r.text
    assert (r.json()["user"], r.json()["role"]) == ("otto", "operator")
    assert auth.limiter.retry_after_s(("testclient", "otto")) == 0.0  # the count is cleared


def test_the_limit_is_per_user_another_one_signs_in_meanwhile(signin, clock):
    client, _, _ = signin
    for _ in range(10):
        client.post("/api/session", json={"user": "mallory", "passphrase": "wrong wrong"})
    assert client.post("/api/session", json={"user": "mallory", "passphrase": "x"}).status_code == 429
    assert client.post("/api/session", json={"user": "otto", "passphrase": PASSPHRASE}).status_code == 200


def test_a_session_token_works_as_bearer_and_signing_out_ends_it(signin, clock):
    client, _, world = signin
    r = client.post("/api/session", json={"user": "otto", "passphrase": PASSPHRASE})
    assert r.status_code == 200, r.text
    session = {"Authorization": f"Bearer {r.json()['token']}"}
    assert r.json()["token"] not in (TOKEN, OTTO_TOKEN)
    me = client.get("/api/whoami", headers=session)
    assert me.status_code == 200 and me.json() == {"user": "otto", "role": "operator", "via": "rest"}
    assert client.post("/api/lease", headers=session).status_code == 200  # an operator's session drives
    audit = [e.message for e in world.events.events if e.kind == "audit"]
    assert any("otto" in m and "signed in from testclient" in m for m in audit), audit

    r = client.delete("/api/session", headers=session)
    assert r.status_code == 200 and r.json() == {"signed_out": True}
    assert client.get("/api/whoami", headers=session).status_code == 401
    audit = [e for e in world.events.events if e.kind == "audit"]
    assert audit[-1].values["user"] == "otto" and "signed out" in audit[-1].message
    assert client.delete("/api/session", headers=session).status_code == 401
    # Signing out with a user's REST token ends no session and leaves the token valid.
    rest = {"Authorization": f"Bearer {OTTO_TOKEN}"}
    assert client.delete("/api/session", headers=rest).status_code == 200
    assert client.get("/api/whoami", headers=rest).status_code == 200


def test_a_refused_sign_in_is_in_the_audit_trail_too(signin):
    client, _, world = signin
    r = client.post("/api/session", json={"user": "otto", "passphrase": "wrong"})
    assert r.status_code == 401
    (event,) = [e for e in world.events.events if e.kind == "audit"]
    assert "sign-in refused (wrong credentials)" in event.message and "'otto'" in event.message
    assert event.values["user"] == "unknown" and event.values["via"] == "sign-in"
    events = client.get("/api/events", headers={"Authorization": f"Bearer {TOKEN}"}).json()["events"]
    assert any("sign-in refused" in e["message"] for e in events)


def test_viewer_sign_ins_and_sign_outs_go_to_the_same_trail():
    """The viewer's gate signs in through the same Authenticator: its hook sees them all."""
    seen = []
    auth = Authenticator(TOKEN, USERS)
    auth.on_event = lambda actor, message: seen.append((None if actor is None else actor.user, message))
    session, _ = auth.sign_in("10.0.0.7", token=TOKEN)
    auth.sign_out(session)
    auth.sign_out(session)  # a second time: nothing was open, nothing to record
    with pytest.raises(Exception, match="wrong"):
        auth.sign_in("10.0.0.8", user="otto", passphrase="nope")
    assert seen == [
        ("console-token", "signed in from 10.0.0.7"),
        ("console-token", "signed out"),
        (None, "sign-in refused (wrong credentials): user 'otto' from 10.0.0.8"),
    ]


def test_a_session_ends_after_its_time(signin, clock):
    from console.auth.signin import SESSION_S

    client, _, _ = signin
    token = client.post("/api/session", json={"user": "otto", "passphrase": PASSPHRASE}).json()["token"]
    clock.now_s += SESSION_S + 1.0
    assert client.get("/api/whoami", headers={"Authorization": f"Bearer {token}"}).status_code == 401


@pytest.mark.parametrize(
    ("token", "user", "role"), [(OTTO_TOKEN, "otto", "operator"), (TOKEN, "console-token", "instructor")]
)
def test_a_token_signs_in(signin, token, user, role):
    client, _, _ = signin
    r = client.post("/api/session", json={"token": token})
    assert r.status_code == 200, r.text
    assert (r.json()["user"], r.json()["role"]) == (user, role)
    me = client.get("/api/whoami", headers={"Authorization": f"Bearer {r.json()['token']}"})
    assert me.json()["user"] == user and me.json()["role"] == role


def test_a_wrong_token_is_401_and_counted(signin):
    client, auth, _ = signin
    r = client.post("/api/session", json={"token": "not-a-token"})
    assert r.status_code == 401 and "Retry-After" not in r.headers
    assert auth.failures == 1


@pytest.mark.parametrize(
    ("next_url", "location"),
    [
        ("http://testserver:8080/?view=operator", "http://testserver:8080/?view=operator"),
        ("https://testserver/console", "https://testserver/console"),
        ("http://evil.example/", "/"),
        ("http://testserver.evil.example/", "/"),
        ("//evil.example/", "/"),
        ("javascript:alert(1)", "/"),
    ],
)
def test_the_form_sends_the_browser_to_next_on_this_host_only(signin, next_url, location):
    client, _, _ = signin
    form = {"user": "otto", "passphrase": PASSPHRASE, "next": next_url}
    r = client.post("/api/session", data=form, follow_redirects=False)
    assert r.status_code == 303, r.text
    assert r.headers["location"] == location


def test_a_failed_form_sign_in_goes_back_to_the_page_with_the_reason(signin):
    client, _, _ = signin
    form = {"user": "otto", "passphrase": "not it at all", "next": "http://testserver:8080/"}
    r = client.post("/api/session", data=form, follow_redirects=False)
    assert r.status_code == 303
    assert r.headers["location"].startswith("http://testserver:8080/?signin_error=wrong%20user")


def test_a_form_without_next_answers_json(signin):
    client, _, _ = signin
    r = client.post("/api/session", data={"user": "otto", "passphrase": PASSPHRASE})
    assert r.status_code == 200 and r.json()["user"] == "otto"


BAD = {
    "not JSON": {"content": b"{user: otto", "headers": {"Content-Type": "application/json"}},
    "a list": {"json": [{"user": "otto", "passphrase": PASSPHRASE}]},
    "a string": {"json": "otto"},
    "a number as the user": {"json": {"user": 5, "passphrase": PASSPHRASE}},
    "a user too long": {"json": {"user": "o" * 65, "passphrase": PASSPHRASE}},
    "a passphrase too long": {"json": {"user": "otto", "passphrase": "p" * 1025}},
    "a token too long": {"json": {"token": "t" * 257}},
    "no credentials": {"json": {}},
    "a user without a passphrase": {"json": {"user": "otto"}},
    "a form with a passphrase too long": {"data": {"user": "otto", "passphrase": "p" * 1025}},
}


@pytest.mark.parametrize("body", list(BAD))
def test_bad_bodies_are_422_and_change_nothing(signin, caplog, body):
    client, auth, world = signin
    events = world.events.total
    with caplog.at_level(logging.INFO, logger="console.auth"):
        r = client.post("/api/session", **BAD[body])
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"][0] == "body"
    assert auth.failures == 0 and not auth.limiter._failures and not auth._sessions
    assert world.events.total == events
    assert not [rec for rec in caplog.records if rec.name == "console.auth"]


def test_a_changed_users_file_is_read_again_while_the_console_runs(tmp_path, clock):
    from console.auth.signin import USERS_CHECK_S
    from console.auth.users import load, save

    path = tmp_path / "users.toml"
    users, otto = Users().add("otto", "operator", PASSPHRASE)
    save(users, path)
    auth = Authenticator(TOKEN, load(path), clock=clock, users_file=path)
    session, _ = auth.sign_in("10.0.0.7", user="otto", passphrase=PASSPHRASE)
    assert auth.by_token(otto).user == "otto" and auth.session(session).user == "otto"
    save(load(path).remove("otto"), path)  # users remove otto, on the running console
    assert auth.by_token(otto) is not None  # not looked at yet
    clock.now_s += USERS_CHECK_S
    assert auth.by_token(otto) is None and auth.session(session) is None  # the token and the session end
    path.write_text("this is not toml [", encoding="utf-8")  # a broken edit keeps the users it had
    clock.now_s += USERS_CHECK_S
    assert auth.by_token(otto) is None and auth.users.get("otto") is None


def test_an_address_guessing_many_users_is_slowed_down_too(signin, clock):
    from console.auth.signin import ADDRESS_FREE_FAILURES

    client, _, _ = signin
    codes = [client.post("/api/session", json={"user": f"user{i}", "passphrase": "x"}).status_code
             for i in range(ADDRESS_FREE_FAILURES + 3)]  # fmt: skip
    assert codes[:ADDRESS_FREE_FAILURES] == [401] * ADDRESS_FREE_FAILURES  # each name's own count is fresh
    assert codes[-1] == 429
    clock.now_s += 120.0  # after the window the address may try again
    assert client.post("/api/session", json={"user": "otto", "passphrase": PASSPHRASE}).status_code == 200
