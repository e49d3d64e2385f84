"""``users``: the users file that ``serve --users`` signs people and scripts in with."""

from __future__ import annotations

import argparse
import getpass
import os
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from console.auth.roles import ROLES
from console.auth.users import (
    MIN_PASSPHRASE,
    Users,
    UsersFileError,
    check_name,
    hash_token,
    load,
    new_token,
    save,
)
from console.cli import CliError

#: The file used when neither --file nor this variable names one.
DEFAULT_FILE = "users.toml"
ENV_FILE = "CONSOLE_USERS"

ABOUT = f"""\
Roles:
  observer    watches everything and may press the e-stop; changes nothing else
  operator    moves the master and the camera, clutches and enables, while holding the control lease
  instructor  everything: configuration, safety bounds, granting the lease and taking it over

The file (default ./{DEFAULT_FILE}, or ${ENV_FILE}, or --file) keeps each user's role, the passphrase as
an scrypt hash and the REST tokens as SHA-256 hashes, never the passphrases or tokens themselves; it is
written readable by its owner only (mode 0600). A token is printed once, when it is made: keep it, or make
a new one with `users token NAME`. Start the console with the file:
  python -m console serve --users users.toml
People then sign in with name and passphrase; scripts send "Authorization: Bearer <token>".
"""

HELP = f"""\
Add, list and remove the console's users, change their roles and hand out REST tokens.

{ABOUT}
examples:
  python -m console users add alice --role operator     asks for alice's passphrase, prints her token
  python -m console users add ci --role observer --no-passphrase      a script: a token, no passphrase
  TOKEN=$(python -m console users token ci)             a new token (stdout); the old ones stop working
  python -m console users role alice instructor
  python -m console users list
  python -m console users remove alice

A running console reads the file again within a second of a change: a removed user's tokens and sessions
stop working, a new role applies (its holder signs in again), a new user may sign in.
"""

#: Each action: its one-line help and what its own --help says before the roles and the file.
ACTIONS = {
    "add": (
        "add a user (or replace one), print their REST token",
        "Add a user with a role, or replace the user of that name (their old tokens stop working).\n"
        f"Asks for the passphrase twice without echo (at least {MIN_PASSPHRASE} characters), or reads one\n"
        "line from stdin when stdin is not a terminal (scripts). Creates the file if it does not exist.\n"
        "Prints the user's new REST token, once.",
    ),
    "list": ("list users and their roles", "List the users, their roles and how they sign in (no hashes)."),
    "remove": ("remove a user", "Remove a user: their passphrase and tokens stop working."),
    "role": ("change a user's role", "Give a user another role; passphrase and tokens stay."),
    "token": (
        "give a user a new REST token (the old ones stop working)",
        "Make a new REST token for a user, replacing all their old ones, and print it, once.",
    ),
}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "users",
        help="add, list and remove users, set roles, hand out REST tokens",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=lambda _args: _no_action(p))
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    parsers = {}
    for name, (short, long) in ACTIONS.items():
        a = actions.add_parser(
            name,
            help=short,
            description=long,
            epilog=ABOUT,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        a.add_argument(
            "--file",
            metavar="PATH",
            default=None,
            help=f"the users file (default: ${ENV_FILE} if set, else ./{DEFAULT_FILE})",
        )
        parsers[name] = a
    parsers["add"].add_argument("name", metavar="NAME", help="letters, digits and _ . -, 1-32 characters")
    parsers["add"].add_argument("--role", required=True, choices=ROLES, help="what the user may do")
    parsers["add"].add_argument(
        "--no-passphrase",
        action="store_true",
        help="no passphrase: signs in with the REST token only (a script)",
    )
    parsers["add"].set_defaults(func=run_add)
    parsers["list"].set_defaults(func=run_list)
    parsers["remove"].add_argument("name", metavar="NAME")
    parsers["remove"].set_defaults(func=run_remove)
    parsers["role"].add_argument("name", metavar="NAME")
    parsers["role"].add_argument("role", metavar="ROLE", choices=ROLES, help=", ".join(ROLES))
    parsers["role"].set_defaults(func=run_role)
    parsers["token"].add_argument("name", metavar="NAME")
    parsers["token"].set_defaults(func=run_token)


def _no_action(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def users_path(flag: str | None) -> Path:
    return Path(flag or os.environ.get(ENV_FILE) or DEFAULT_FILE)


def _load(path: Path, missing_ok: bool = False) -> Users:
    if missing_ok and not path.exists():
        return Users()
    try:
        return load(path)
    except UsersFileError as exc:
        hint = " (python -m console users add NAME --role ROLE creates it)" if not path.exists() else ""
        raise CliError(f"{exc}{hint}") from None


def _save(users: Users, path: Path) -> None:
    try:
        save(users, path)
    except OSError as exc:
        raise CliError(f"{path}: cannot write it ({exc.strerror or exc})") from None


def _print_token(name: str, token: str) -> None:
    """The explanation on stderr and the token alone on stdout, so `TOKEN=$(... users token ci)` works."""
    print(
        f"REST token for {name}, shown only now (the file keeps only its hash); send it as\n"
        f"  Authorization: Bearer <token>",
        file=sys.stderr,
        flush=True,
    )
    print(token, flush=True)


def read_passphrase(name: str) -> str:
    """Twice without echo from the terminal, or one line from stdin when it is not a terminal."""
    if not sys.stdin.isatty():
        line = sys.stdin.readline()
        if not line:
            raise CliError("no passphrase on stdin (one line), and stdin is not a terminal; nothing written")
        phrase = line.removesuffix("\n").removesuffix("\r")
        _check_length(phrase)
        return phrase
    try:
        phrase = getpass.getpass(f"Passphrase for {name}: ")
        _check_length(phrase)
        again = getpass.getpass("The same again: ")
    except EOFError:
        raise CliError("no passphrase given; nothing written") from None
    if again != phrase:
        raise CliError("the two passphrases differ; nothing written")
    return phrase


def _check_length(phrase: str) -> None:
    if len(phrase) < MIN_PASSPHRASE:
        raise CliError(
            f"the passphrase must have at least {MIN_PASSPHRASE} characters (a script without one: "
            f"--no-passphrase); nothing written"
        )


def run_add(args: argparse.Namespace) -> int:
    path = users_path(args.file)
    users = _load(path, missing_ok=True)
    try:
        check_name(args.name)
    except UsersFileError as exc:
        raise CliError(str(exc)) from None
    phrase = None if args.no_passphrase else read_passphrase(args.name)
    replaced = users.get(args.name) is not None
    try:
        users, token = users.add(args.name, args.role, phrase)
    except UsersFileError as exc:
        raise CliError(str(exc)) from None
    _save(users, path)
    how = "token only" if phrase is None else "passphrase and token"
    done = f"replaced {args.name} in" if replaced else f"added {args.name} to"
    print(f"{done} {path} ({args.role}, {how})", file=sys.stderr)
    _print_token(args.name, token)
    return 0


def run_list(args: argparse.Namespace) -> int:
    path = users_path(args.file)
    users = _load(path)
    if not users.users:
        print(f"no users in {path}")
        return 0
    width = max(len(name) for name in users.users)
    for user in sorted(users.users.values(), key=lambda u: u.name):
        tokens = f"{len(user.tokens)} token{'' if len(user.tokens) == 1 else 's'}"
        how = tokens if user.passphrase is None else f"passphrase, {tokens}"
        print(f"{user.name:<{width}}  {user.role:<10}  {how}")
    return 0


def _change(args: argparse.Namespace, change: Callable[[Users], Users]) -> Path:
    path = users_path(args.file)
    try:
        users = change(_load(path))
    except UsersFileError as exc:
        raise CliError(f"{path}: {exc}") from None
    _save(users, path)
    return path


def run_remove(args: argparse.Namespace) -> int:
    path = _change(args, lambda users: users.remove(args.name))
    print(f"removed {args.name} from {path}")
    return 0


def run_role(args: argparse.Namespace) -> int:
    path = _change(args, lambda users: users.set_role(args.name, args.role))
    print(f"{args.name} is now {args.role} in {path}")
    return 0


def run_token(args: argparse.Namespace) -> int:
    token = new_token()

    def renew(users: Users) -> Users:
        user = users.get(args.name)
        if user is None:
            raise UsersFileError(f"no user {args.name!r}")
        return users.with_user(replace(user, tokens=(hash_token(token),)))

    _change(args, renew)
    _print_token(args.name, token)
    return 0
