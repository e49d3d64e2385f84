"""Benchmark rows for who may command the world: the loop's lease check, and signing in by passphrase.

The lease check (:func:`console.sim.lease.authorize`) runs in the 1 kHz loop for every signed command, a
browser's master targets included (up to one a tick), so it must be a small part of a tick's 1 ms. Signing
in costs one scrypt verification (n = 2^14, r = 8: about 16 MB and tens of ms by design, the price of a
guess); the row is informative, its target only says a person is not kept waiting.
"""

from __future__ import annotations

import statistics
import time

from console.bench import best_of, row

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
