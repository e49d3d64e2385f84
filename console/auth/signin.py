"""Signing in: tokens, passphrases, sessions, and the limit on failed attempts.

:class:`Authenticator` answers "who is this?" for a bearer token (the console's own ``CONSOLE_TOKEN`` is the
instructor's, a user's REST token theirs, a session's its user's) and signs users in by passphrase or token
into a session (a random id, kept in memory for :data:`SESSION_S`). Failed sign-ins are counted per
(address, user): after :data:`FREE_FAILURES` within :data:`WINDOW_S` each further attempt waits twice as
long as the one before (from 1 s, at most :data:`MAX_WAIT_S`), refused meanwhile without looking at the
passphrase, and every failure is logged; an address is counted too, whatever user it names, with
:data:`ADDRESS_FREE_FAILURES` free. A success clears that address's count for that user. The users file is
read again when it changes.
"""

from __future__ import annotations

import hmac
import logging
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from console.auth.roles import Actor
from console.auth.users import Users, UsersFileError, passphrase_matches
from console.auth.users import load as load_users

log = logging.getLogger("console.auth")

SESSION_S = 12 * 3600.0
FREE_FAILURES = 5
WINDOW_S = 60.0
MAX_WAIT_S = 30.0
#: Failed sign-ins from one address, whatever the user names, before it waits as well (a guesser trying many
#: names is slowed down by its address).
ADDRESS_FREE_FAILURES = 20
#: How often the users file is looked at for a change (s).
USERS_CHECK_S = 1.0
#: The instructor the console's own token stands for.
TOKEN_USER = "console-token"


class SignInRefused(Exception):
    """A refused sign-in: ``reason`` for the person, ``retry_after_s`` when rate-limited."""

    def __init__(self, reason: str, retry_after_s: float = 0.0):
        super().__init__(reason)
        self.reason = reason
        self.retry_after_s = retry_after_s


@dataclass
class _Failures:
    times: list[float]
    blocked_until: float = 0.0
    wait_s: float = 0.0


class SignInLimiter:
    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self.clock = clock
        self._lock = threading.Lock()
        self._failures: dict[tuple[str, str], _Failures] = {}

    def retry_after_s(self, *keys: tuple[str, str]) -> float:
        """How long the longest wait of ``keys`` still lasts (s; 0: none waits)."""
        now = self.clock()
        with self._lock:
            found = [f for f in map(self._failures.get, keys) if f is not None]
            return max((max(f.blocked_until - now, 0.0) for f in found), default=0.0)

    def failed(self, key: tuple[str, str], free: int = FREE_FAILURES) -> None:
        now = self.clock()
        with self._lock:
            f = self._failures.setdefault(key, _Failures([]))
            f.times = [t for t in f.times if now - t < WINDOW_S] + [now]
            if len(f.times) > free:
                f.wait_s = min(max(2 * f.wait_s, 1.0), MAX_WAIT_S)
                f.blocked_until = now + f.wait_s
            if len(self._failures) > 10_000:  # many addresses: forget the oldest
                self._failures.pop(next(iter(self._failures)))

    def succeeded(self, key: tuple[str, str]) -> None:
        with self._lock:
            self._failures.pop(key, None)


class Authenticator:
    """Tokens, passphrases and sessions of one console (see the module)."""

    def __init__(
        self,
        console_token: str,
        users: Users | None = None,
        *,
        open_viewing: bool = False,
        clock: Callable[[], float] = time.monotonic,
        users_file: str | Path | None = None,
    ):
        self.console_token = console_token
        self._users = users or Users()
        #: The users file ``users`` came from: read again when it changes (``users add``, ``remove``,
        #: ``role`` on a running console take effect within :data:`USERS_CHECK_S`, sessions included).
        self.users_file = Path(users_file) if users_file is not None else None
        self._users_stamp = _stamp(self.users_file)
        self._users_checked = clock()
        #: Browsers that have not signed in may watch (as observers) instead of seeing only the sign-in form.
        self.open_viewing = open_viewing
        self.clock = clock
        self.limiter = SignInLimiter(clock)
        self._sessions: dict[str, tuple[str, str, float]] = {}  # id -> (user, role, expires)
        self._lock = threading.Lock()
        self.failures = 0
        #: ``on_event(actor, message)`` for every sign-in, failed sign-in (actor None) and sign-out, through
        #: the REST API or the viewer alike: the console records them in the loop's audit trail.
        self.on_event: Callable[[Actor | None, str], None] | None = None

    @property
    def users(self) -> Users:
        """The users, read again from :attr:`users_file` when it changed (a file that no longer reads keeps
        the users it had, and says so in the log)."""
        if self.users_file is None or self.clock() - self._users_checked < USERS_CHECK_S:
            return self._users
        self._users_checked = self.clock()
        stamp = _stamp(self.users_file)
        if stamp != self._users_stamp:
            self._users_stamp = stamp
            try:
                self._users = load_users(self.users_file)
                log.info("users file %s read again: %d users", self.users_file, len(self._users.users))
            except UsersFileError as exc:
                log.error("users file changed but does not read; keeping the users it had: %s", exc)
        return self._users

    # who is this? ---------------------------------------------------------------------------------
    def by_token(self, token: str | None, via: str = "rest") -> Actor | None:
        """The actor a bearer token or session id stands for, or None."""
        if not token:
            return None
        if hmac.compare_digest(token.encode(), self.console_token.encode()):
            return Actor(TOKEN_USER, "instructor", via)
        user = self.users.by_token(token)
        if user is not None:
            return Actor(user.name, user.role, via)
        return self.session(token, via)

    def session(self, session_id: str | None, via: str = "browser") -> Actor | None:
        if not session_id:
            return None
        with self._lock:
            entry = self._sessions.get(session_id)
            if entry is None:
                return None
            user, role, expires = entry
            if self.clock() > expires:
                del self._sessions[session_id]
                return None
        current = self.users.get(user)
        if user != TOKEN_USER and (current is None or current.role != role):
            return None  # removed or given another role since: sign in again
        return Actor(user, role, via)

    # signing in -----------------------------------------------------------------------------------
    def sign_in(self, address: str, *, user: str | None = None, passphrase: str | None = None,
                token: str | None = None) -> tuple[str, Actor]:  # fmt: skip
        """A new session for a user and passphrase, or for a token; :class:`SignInRefused` otherwise."""
        key, by_address = (address, user or "<token>"), (address, "*")
        wait = self.limiter.retry_after_s(key, by_address)
        if wait > 0:  # logged, not recorded: the limiter bounds what a guesser can write into the trail
            self._log_failure(address, user, "rate-limited", record=False)
            raise SignInRefused(f"too many failed sign-ins: try again in {wait:.0f} s", wait)
        actor = self._check(user, passphrase, token)
        if actor is None:
            self.limiter.failed(key)
            self.limiter.failed(by_address, ADDRESS_FREE_FAILURES)
            self._log_failure(address, user, "wrong credentials")
            raise SignInRefused(
                "wrong user, passphrase or token", self.limiter.retry_after_s(key, by_address)
            )
        self.limiter.succeeded(key)
        session_id = secrets.token_urlsafe(32)
        with self._lock:
            self._sessions[session_id] = (actor.user, actor.role, self.clock() + SESSION_S)
        log.info("sign-in: %s from %s", actor.user, address)
        self._tell(actor, f"signed in from {address}")
        return session_id, actor

    def sign_out(self, session_id: str) -> None:
        actor = self.session(session_id)
        with self._lock:
            gone = self._sessions.pop(session_id, None)
        if gone is not None and actor is not None:
            self._tell(actor, "signed out")

    def _tell(self, actor: Actor | None, message: str) -> None:
        if self.on_event is None:
            return
        try:
            self.on_event(actor, message)
        except Exception:  # the record of a sign-in must not stop it
            log.exception("the sign-in event could not be recorded")

    def _check(self, user, passphrase, token) -> Actor | None:
        if token:
            actor = self.by_token(token)
            return None if actor is None else Actor(actor.user, actor.role, "browser")
        if not user or passphrase is None:
            return None
        found = self.users.get(user)
        if found is None or found.passphrase is None:
            # The same work as a real check, so that a missing user takes as long as a wrong passphrase.
            passphrase_matches(_DUMMY_HASH, passphrase)
            return None
        if not passphrase_matches(found.passphrase, passphrase):
            return None
        return Actor(found.name, found.role, "browser")

    def _log_failure(self, address: str, user: str | None, why: str, record: bool = True) -> None:
        self.failures += 1
        log.warning("sign-in refused (%s): user %r from %s", why, (user or "<token>")[:64], address)
        if record:
            self._tell(None, f"sign-in refused ({why}): user {(user or '<token>')[:64]!r} from {address}")


_DUMMY_HASH = "scrypt:16384:8:1:" + "00" * 16 + ":" + "00" * 32


def _stamp(path: Path | None) -> tuple | None:
    """What tells a changed file: its modification time and size (None: no file, or none to read)."""
    if path is None:
        return None
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)
