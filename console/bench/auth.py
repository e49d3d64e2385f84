"""Benchmark rows for who may command the world: the loop's lease check, signing in by passphrase, signing
in to a live scene in Chromium, and the loop's rate while five signed-in observers stream.

The lease check (:func:`console.sim.lease.authorize`) runs in the 1 kHz loop for every signed command, a
browser's master targets included (up to one a tick), so it must be a small part of a tick's 1 ms. Signing
in costs one scrypt verification (n = 2^14, r = 8: about 16 MB and tens of ms by design, the price of a
guess); the row is informative, its target only says a person is not kept waiting.
"""

from __future__ import annotations

import functools
import statistics
import time

from console.bench import best_of, row
from console.bench.hand import CirclingHand
from console.bench.readings import loop_readings

#: Rounds and calls per round of the lease check (best round's mean).
LEASE_REPEAT, LEASE_NUMBER = 7, 20_000
#: Sign-ins timed (median).
SIGN_INS = 5


@row("auth: lease check per command", unit="us", op="<=", target=5.0, group="auth")
def lease_check() -> float:
    """An operator holding the lease sends a master target: its role, the lease's expiry and holder."""
    from console.auth.roles import Actor
    from console.sim import commands as cmd
    from console.sim import lease
    from console.sim.world import World

    w = World()
    operator = Actor("otto", "operator", "browser #1", client=1)
    lease.take(w, operator)
    target = cmd.SetMasterTarget((0.0, -0.05, 0.17), (1.0, 0.0, 0.0, 0.0))
    seconds = best_of(lambda: lease.authorize(w, operator, target), repeat=LEASE_REPEAT, number=LEASE_NUMBER)
    return 1e6 * seconds


@row("auth: passphrase sign-in", unit="s", op="<=", target=2.0, group="auth")
def passphrase_sign_in() -> float:
    """``Authenticator.sign_in`` with the right passphrase (one scrypt verification), median of a few."""
    from console.auth.signin import Authenticator
    from console.auth.users import Users

    passphrase = "correct horse battery"
    users, _ = Users().add("otto", "operator", passphrase)
    auth = Authenticator("bench-token", users)
    times = []
    for _ in range(SIGN_INS):
        t0 = time.perf_counter()
        auth.sign_in("127.0.0.1", user="otto", passphrase=passphrase)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


#: Observers streaming at once, seconds of streaming before the loop is read, one-second readings.
OBSERVERS, WARMUP_S, READINGS = 5, 2.0, 4
#: Sign-ins to a live scene timed in Chromium (median).
PAGE_SIGN_INS = 3
PASSPHRASE = "correct horse battery"


@functools.lru_cache(maxsize=1)
def _console_session() -> dict[str, float]:
    """The whole console (loop process, viewer behind its sign-in gate, REST API) with a users file: five
    websocket observers signed in stream the scene while the operator's target circles; then a Chromium
    page signs in through the form, timed from the click to its Control box naming the user."""
    import tempfile

    from console.app import Console
    from console.auth.users import Users, save
    from console.config import Settings
    from console.ui.probe import ViewerProbe

    folder = tempfile.mkdtemp(prefix="console-bench-auth-")
    users, _token = Users().add("olga", "observer", PASSPHRASE)
    save(users, f"{folder}/users.toml")
    console = Console(Settings(viewer_port=0, api_port=0, record=False, users_file=f"{folder}/users.toml"),
                      token="bench-token").start()  # fmt: skip
    probes: list = []
    hand: CirclingHand | None = None
    try:
        assert console.auth is not None and console.signin is not None and console.loop is not None
        loop = console.loop
        for _ in range(OBSERVERS):
            session, _actor = console.auth.sign_in("127.0.0.1", user="olga", passphrase=PASSPHRASE)
            cookie = {"Cookie": f"{console.signin.cookie_name}={session}"}
            probes.append(ViewerProbe(console.viewer.get_port(), headers=cookie).start())
        hand = CirclingHand(loop).start()
        time.sleep(WARMUP_S)
        rate_hz, _p99_ms = loop_readings(loop, READINGS)
        streamed = min(len(p.find(lambda m: m["type"] == "SetPositionMessage")) for p in probes)
        if streamed == 0:
            raise RuntimeError("an observer received no scene updates while the loop's rate was read")
        hand.stop()
        for p in probes:
            p.stop()
        probes = []
        return {"rate_hz": rate_hz, "sign_in_s": _page_sign_in(console)}
    finally:
        if hand is not None:
            hand.stop()
        for p in probes:
            p.stop()
        console.stop()


def _page_sign_in(console) -> float:
    from playwright.sync_api import sync_playwright

    from console.ui.page import CHROMIUM_ARGS, VIEWPORT, chromium_path

    times = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        try:
            # A lab browser that has opened the console before (its scripts cached), signed out.
            context = browser.new_context(viewport=VIEWPORT)  # type: ignore[arg-type]
            for _ in range(PAGE_SIGN_INS):
                context.clear_cookies()
                page = context.new_page()
                page.goto(console.viewer_url + "/")
                page.fill("#user", "olga")
                page.fill("#passphrase", PASSPHRASE)
                t0 = time.perf_counter()
                page.get_by_role("button", name="Sign in").click()
                page.get_by_text("Signed in as olga", exact=False).wait_for(timeout=60_000)
                times.append(time.perf_counter() - t0)
                page.close()
            context.close()
        finally:
            browser.close()
    return statistics.median(times)


@row("auth: loop rate, five signed-in observers streaming (worst second)", unit="Hz", op=">=", target=999.0,
     group="auth")  # fmt: skip
def loop_rate_observers() -> float:
    return _console_session()["rate_hz"]


@row("auth: sign-in to a live scene in Chromium, median", unit="s", op="<=", target=2.0, group="auth")
def sign_in_to_scene() -> float:
    """From the sign-in form's click to the page's Control box naming the user: the REST sign-in, the
    redirect, viser's page and scripts, the websocket and the whole scene streamed to it."""
    return _console_session()["sign_in_s"]
