"""The users file (``serve --users users.toml``): each user's role, passphrase hash and REST token hashes.

::

    [users.alice]
    role = "operator"
    passphrase = "scrypt:16384:8:1:<salt hex>:<key hex>"
    tokens = ["sha256:<hex>"]

Passphrases are stored as scrypt hashes (``hashlib.scrypt``, n = 2^14, r = 8, p = 1, a 16-byte random salt,
a 32-byte key); REST tokens are 32 random bytes handed out once and stored as their SHA-256 (a token is
random, so one hash pass is enough). Every comparison is constant-time (``hmac.compare_digest``).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import secrets
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from console.auth.roles import role_error

SCRYPT_N, SCRYPT_R, SCRYPT_P, SCRYPT_KEY_BYTES = 2**14, 8, 1, 32
#: User names: letters, digits, ``_ . -``, up to 32 characters.
NAME = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")
#: Passphrases shorter than this are refused when set.
MIN_PASSPHRASE = 8


class UsersFileError(ValueError):
    """A users file that cannot be read, or a value it cannot hold; the message says where and why."""


def hash_passphrase(passphrase: str, salt: bytes | None = None) -> str:
    salt = os.urandom(16) if salt is None else salt
    key = hashlib.scrypt(
        passphrase.encode(), salt=salt, n=SCRYPT_N, r=SCRYPT_R, p=SCRYPT_P, dklen=SCRYPT_KEY_BYTES
    )
    return f"scrypt:{SCRYPT_N}:{SCRYPT_R}:{SCRYPT_P}:{salt.hex()}:{key.hex()}"


def passphrase_matches(stored: str, passphrase: str) -> bool:
    """Whether ``passphrase`` hashes to ``stored`` (constant-time in the key; False for a malformed hash)."""
    try:
        kind, n, r, p, salt, key = stored.split(":")
        if kind != "scrypt":
            return False
        want = bytes.fromhex(key)
        got = hashlib.scrypt(passphrase.encode(), salt=bytes.fromhex(salt), n=int(n), r=int(r), p=int(p),
                             dklen=len(want))  # fmt: skip
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(got, want)


def hash_token(token: str) -> str:
    return "sha256:" + hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    return secrets.token_urlsafe(32)


@dataclass(frozen=True)
class User:
    name: str
    role: str
    passphrase: str | None = None  # the scrypt hash
    tokens: tuple[str, ...] = ()  # SHA-256 hashes


@dataclass(frozen=True)
class Users:
    users: dict[str, User] = field(default_factory=dict)

    def get(self, name: str) -> User | None:
        return self.users.get(name)

    def by_token(self, token: str) -> User | None:
        """The user a REST token belongs to (every stored hash compared, constant-time each)."""
        h = hash_token(token).encode()
        found = None
        for user in self.users.values():
            for stored in user.tokens:
                if hmac.compare_digest(stored.encode(), h):
                    found = user
        return found

    def with_user(self, user: User) -> Users:
        return Users({**self.users, user.name: user})

    def add(self, name: str, role: str, passphrase: str | None) -> tuple[Users, str]:
        """A new (or replaced) user with ``role`` and ``passphrase``, and a fresh REST token for them."""
        check_name(name)
        error = role_error(role)
        if error:
            raise UsersFileError(error)
        if passphrase is not None and len(passphrase) < MIN_PASSPHRASE:
            raise UsersFileError(f"the passphrase must have at least {MIN_PASSPHRASE} characters")
        token = new_token()
        user = User(
            name, role, None if passphrase is None else hash_passphrase(passphrase), (hash_token(token),)
        )
        return self.with_user(user), token

    def remove(self, name: str) -> Users:
        if name not in self.users:
            raise UsersFileError(f"no user {name!r}")
        return Users({k: v for k, v in self.users.items() if k != name})

    def set_role(self, name: str, role: str) -> Users:
        error = role_error(role)
        if error:
            raise UsersFileError(error)
        user = self.users.get(name)
        if user is None:
            raise UsersFileError(f"no user {name!r}")
        return self.with_user(replace(user, role=role))


def check_name(name: str) -> None:
    if not NAME.match(name):
        raise UsersFileError(f"user name {name!r}: letters, digits and _ . - only, 1-32 characters")


def load(path: str | Path) -> Users:
    """The users of ``path``, or :class:`UsersFileError` naming the file and the entry that is wrong."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UsersFileError(f"{p}: cannot read it ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UsersFileError(f"{p}: not TOML ({exc})") from None
    table = data.get("users", {})
    if not isinstance(table, dict):
        raise UsersFileError(f"{p}: [users] must be a table")
    users: dict[str, User] = {}
    for name, entry in table.items():
        where = f"{p}: users.{name}"
        try:
            check_name(name)
        except UsersFileError as exc:
            raise UsersFileError(f"{where}: {exc}") from None
        if not isinstance(entry, dict):
            raise UsersFileError(f"{where} must be a table")
        role = entry.get("role")
        error = role_error(role)
        if error:
            raise UsersFileError(f"{where}: {error}")
        phrase = entry.get("passphrase")
        if phrase is not None and (not isinstance(phrase, str) or not phrase.startswith("scrypt:")):
            raise UsersFileError(f"{where}: passphrase must be a scrypt hash (python -m console users add)")
        tokens = entry.get("tokens", [])
        if not isinstance(tokens, list) or not all(
            isinstance(t, str) and t.startswith("sha256:") for t in tokens
        ):
            raise UsersFileError(f"{where}: tokens must be a list of sha256 hashes")
        users[name] = User(name, str(role), phrase, tuple(tokens))
    return Users(users)


def dump(users: Users) -> str:
    lines = ["# Users of the telesurgery console: python -m console users --help", ""]
    for user in users.users.values():
        lines.append(f"[users.{_quote_key(user.name)}]")
        lines.append(f'role = "{user.role}"')
        if user.passphrase is not None:
            lines.append(f'passphrase = "{user.passphrase}"')
        lines.append("tokens = [" + ", ".join(f'"{t}"' for t in user.tokens) + "]")
        lines.append("")
    return "\n".join(lines)


def save(users: Users, path: str | Path) -> None:
    """Write the users file (readable by its owner only), replacing it whole."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)  # a stale temporary file keeps its mode through O_CREAT: set it
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(dump(users))
    os.replace(tmp, p)


def _quote_key(name: str) -> str:
    return name if re.match(r"^[A-Za-z0-9_-]+$", name) else f'"{name}"'
