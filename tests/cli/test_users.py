"""``users`` as people and scripts run it: the real CLI in a subprocess, in a temporary directory, the file
read back with :mod:`console.auth.users`."""

from __future__ import annotations

import os
import select
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from console.auth.users import load, passphrase_matches

ROOT = Path(__file__).resolve().parents[2]
PHRASE = "correct horse battery"


def cli_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "CONSOLE_USERS"}
    return {**env, "PYTHONPATH": str(ROOT), **extra}


def users(cwd: Path, *args: str, stdin: str = "", **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "console", "users", *args],
        cwd=cwd,
        input=stdin,
        capture_output=True,
        text=True,
        env=cli_env(**env),
        timeout=60,
    )


def users_at_terminal(cwd: Path, *args: str, answers: tuple[str, ...]) -> tuple[int, str, str, str]:
    """The CLI with a terminal for stdin (a pty): each answer typed once its prompt is on stderr. Returns
    the exit code, stdout, stderr and what the terminal echoed back."""
    leader, follower = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "console", "users", *args],
        cwd=cwd,
        stdin=follower,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=cli_env(),
        start_new_session=True,  # no controlling terminal: getpass reads the pty on stdin
    )
    os.close(follower)
    err = b""
    try:
        assert proc.stderr is not None
        for answer in answers:
            asked = len(err)  # each answer waits for a prompt after the one before
            deadline = time.monotonic() + 30
            while not err[asked:].rstrip().endswith(b":"):
                assert time.monotonic() < deadline, err
                if select.select([proc.stderr], [], [], 0.5)[0]:
                    chunk = os.read(proc.stderr.fileno(), 4096)
                    assert chunk, err  # the process ended before asking
                    err += chunk
            os.write(leader, answer.encode() + b"\n")
            err += b"\n"
        out, rest = proc.communicate(timeout=60)
        echoed = b""
        while select.select([leader], [], [], 0)[0]:
            try:
                chunk = os.read(leader, 4096)
            except OSError:  # Linux: EIO once the other end is closed and drained
                break
            if not chunk:
                break
            echoed += chunk
    finally:
        os.close(leader)
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, out.decode(), (err + rest).decode(), echoed.decode(errors="replace")


def add(cwd: Path, name: str, role: str, phrase: str = PHRASE) -> str:
    done = users(cwd, "add", name, "--role", role, stdin=phrase + "\n")
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_add_stores_a_verifying_hash_and_prints_the_token_once(tmp_path):
    done = users(tmp_path, "add", "alice", "--role", "operator", stdin=PHRASE + "\n")
    assert done.returncode == 0, done.stderr
    token = done.stdout.strip()
    assert "shown only now" in done.stderr and "Authorization: Bearer <token>" in done.stderr
    path = tmp_path / "users.toml"
    stored = load(path)
    alice = stored.get("alice")
    assert alice is not None and alice.role == "operator"
    assert alice.passphrase is not None and passphrase_matches(alice.passphrase, PHRASE)
    assert not passphrase_matches(alice.passphrase, PHRASE + "!")
    found = stored.by_token(token)
    assert found is not None and found.name == "alice"
    text = path.read_text()
    assert PHRASE not in text and token not in text


def test_the_file_is_readable_by_its_owner_only(tmp_path):
    add(tmp_path, "alice", "operator")
    assert stat.S_IMODE((tmp_path / "users.toml").stat().st_mode) == 0o600
    add(tmp_path, "bob", "observer")  # rewritten whole: still 0600
    assert stat.S_IMODE((tmp_path / "users.toml").stat().st_mode) == 0o600


def test_add_again_replaces_the_user_and_their_old_token(tmp_path):
    old = add(tmp_path, "alice", "operator")
    new = add(tmp_path, "alice", "instructor", "another passphrase")
    stored = load(tmp_path / "users.toml")
    assert stored.by_token(old) is None
    alice = stored.by_token(new)
    assert alice is not None and alice.role == "instructor"


def test_a_script_without_a_passphrase_has_a_token_only(tmp_path):
    done = users(tmp_path, "add", "ci", "--role", "observer", "--no-passphrase")
    assert done.returncode == 0, done.stderr
    ci = load(tmp_path / "users.toml").by_token(done.stdout.strip())
    assert ci is not None and ci.name == "ci" and ci.passphrase is None


def test_list_shows_names_and_roles_never_hashes(tmp_path):
    add(tmp_path, "alice", "operator")
    add(tmp_path, "bob", "instructor")
    done = users(tmp_path, "list")
    assert done.returncode == 0, done.stderr
    rows = [line.split()[:2] for line in done.stdout.splitlines()]
    assert rows == [["alice", "operator"], ["bob", "instructor"]]
    assert "scrypt" not in done.stdout and "sha256" not in done.stdout


def test_role_changes_the_role_and_keeps_passphrase_and_token(tmp_path):
    token = add(tmp_path, "alice", "operator")
    done = users(tmp_path, "role", "alice", "instructor")
    assert done.returncode == 0, done.stderr
    alice = load(tmp_path / "users.toml").by_token(token)
    assert alice is not None and alice.role == "instructor"
    assert alice.passphrase is not None and passphrase_matches(alice.passphrase, PHRASE)


def test_token_replaces_the_old_tokens(tmp_path):
    old = add(tmp_path, "alice", "operator")
    done = users(tmp_path, "token", "alice")
    assert done.returncode == 0, done.stderr
    new = done.stdout.strip()
    assert "shown only now" in done.stderr
    stored = load(tmp_path / "users.toml")
    assert stored.by_token(old) is None
    alice = stored.by_token(new)
    assert alice is not None and alice.name == "alice"
    assert len(stored.users["alice"].tokens) == 1


def test_remove_takes_the_user_and_their_token_away(tmp_path):
    token = add(tmp_path, "alice", "operator")
    add(tmp_path, "bob", "observer")
    done = users(tmp_path, "remove", "alice")
    assert done.returncode == 0, done.stderr
    stored = load(tmp_path / "users.toml")
    assert set(stored.users) == {"bob"} and stored.by_token(token) is None


@pytest.mark.parametrize("action", [("remove", "carol"), ("role", "carol", "operator"), ("token", "carol")])
def test_an_unknown_user_is_an_error_and_changes_nothing(tmp_path, action):
    add(tmp_path, "alice", "operator")
    before = (tmp_path / "users.toml").read_bytes()
    done = users(tmp_path, *action)
    assert done.returncode == 2 and "no user 'carol'" in done.stderr and "Traceback" not in done.stderr
    assert done.stdout == ""
    assert (tmp_path / "users.toml").read_bytes() == before


@pytest.mark.parametrize("phrase", ["short", ""])
def test_a_short_passphrase_is_refused_and_nothing_written(tmp_path, phrase):
    done = users(tmp_path, "add", "alice", "--role", "operator", stdin=phrase + "\n")
    assert done.returncode == 2 and "at least 8 characters" in done.stderr
    assert not (tmp_path / "users.toml").exists()
    add(tmp_path, "bob", "observer")
    before = (tmp_path / "users.toml").read_bytes()
    done = users(tmp_path, "add", "alice", "--role", "operator", stdin=phrase + "\n")
    assert done.returncode == 2 and done.stdout == ""
    assert (tmp_path / "users.toml").read_bytes() == before


def test_at_a_terminal_the_passphrase_is_asked_twice(tmp_path):
    code, out, err, echoed = users_at_terminal(
        tmp_path, "add", "alice", "--role", "operator", answers=(PHRASE, PHRASE)
    )
    assert code == 0, err
    assert "Passphrase for alice:" in err and "The same again:" in err
    assert PHRASE not in echoed and PHRASE not in err and PHRASE not in out
    alice = load(tmp_path / "users.toml").by_token(out.strip())
    assert alice is not None and alice.passphrase is not None and passphrase_matches(alice.passphrase, PHRASE)


def test_at_a_terminal_two_different_passphrases_are_refused_and_nothing_written(tmp_path):
    add(tmp_path, "bob", "observer")
    before = (tmp_path / "users.toml").read_bytes()
    code, out, err, _ = users_at_terminal(
        tmp_path, "add", "alice", "--role", "operator", answers=(PHRASE, PHRASE + "x")
    )
    assert code == 2 and "differ" in err and out == ""
    assert (tmp_path / "users.toml").read_bytes() == before


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[users.alice\nrole = 1", "not TOML"),
        ('[users.alice]\nrole = "surgeon"\n', "unknown role 'surgeon'"),
        ('[users.alice]\nrole = "operator"\npassphrase = "hunter22"\n', "passphrase must be a scrypt hash"),
    ],
)
@pytest.mark.parametrize("action", [("list",), ("add", "bob", "--role", "observer"), ("token", "alice")])
def test_a_bad_file_is_an_error_with_exit_code_2(tmp_path, content, message, action):
    (tmp_path / "users.toml").write_text(content)
    done = users(tmp_path, *action, stdin=PHRASE + "\n")
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("error: users.toml") and message in done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert (tmp_path / "users.toml").read_text() == content


def test_list_without_a_file_says_how_to_make_one(tmp_path):
    done = users(tmp_path, "list")
    assert done.returncode == 2 and "users add NAME --role ROLE creates it" in done.stderr


def test_the_file_comes_from_file_flag_then_environment_then_default(tmp_path):
    env_file, flag_file = tmp_path / "env.toml", tmp_path / "flag.toml"
    assert users(tmp_path, "add", "e", "--role", "observer", "--no-passphrase",
                 CONSOLE_USERS=str(env_file)).returncode == 0  # fmt: skip
    assert users(tmp_path, "add", "f", "--role", "observer", "--no-passphrase", "--file", str(flag_file),
                 CONSOLE_USERS=str(env_file)).returncode == 0  # fmt: skip
    assert set(load(env_file).users) == {"e"} and set(load(flag_file).users) == {"f"}
    assert not (tmp_path / "users.toml").exists()


@pytest.mark.parametrize("action", [(), ("add",), ("list",), ("remove",), ("role",), ("token",)])
def test_help_explains_roles_hashes_and_serve(tmp_path, action):
    done = users(tmp_path, *action, "--help")
    assert done.returncode == 0
    for words in (
        "observer",
        "e-stop",
        "control lease",
        "taking it over",
        "scrypt",
        "serve --users users.toml",
    ):
        assert words in done.stdout, words
