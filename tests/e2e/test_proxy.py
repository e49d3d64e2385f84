"""The console behind a real TLS reverse proxy (nginx), in real headless Chromium: the page through TLS is
the sign-in form, which posts to the API's TLS port; signing in there loads the console over ``wss://``
(the proxied websocket, its ``Origin`` the proxy's), the session cookie is ``Secure``, the Control box
takes the lease, and REST through the proxy answers with a user's token.

The nginx configuration is the block ``docs/deployment.md`` shows users, read from that page, with this
test's certificate and ports, and every path nginx writes in the test's directory (pid, logs, temp files):
no root paths, no system nginx touched.
"""

from __future__ import annotations

import contextlib
import datetime
import ipaddress
import os
import pwd
import re
import shutil
import socket
import ssl
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from console.app import Console
from console.auth.users import Users, save
from console.config import Settings
from console.net import free_port
from console.ui.page import VIEWPORT, dismiss_software_webgl_warning
from tests.e2e.conftest import ARTIFACTS, chromium

pytestmark = pytest.mark.browser

PASSPHRASE = "correct horse battery"
#: nginx answers on its ports within this long (it starts in well under a second).
NGINX_START_S = 15.0
#: nginx exits within this long of SIGQUIT (a graceful stop; SIGKILL after it).
NGINX_STOP_S = 10.0


def nginx_path() -> str | None:
    """Debian's nginx (in /usr/sbin, which a non-root PATH may lack)."""
    return shutil.which("nginx") or shutil.which("nginx", path="/usr/sbin:/usr/local/sbin")


def self_signed(directory: Path, host: str = "127.0.0.1") -> tuple[Path, Path]:
    """A certificate for ``host`` (an IP address, in the subject alternative names) signed by its own key,
    usable as its own CA (httpx verifies against it), and that key: ``(cert.pem, key.pem)``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, host)])
    now = datetime.datetime.now(datetime.UTC)
    usage = x509.KeyUsage(
        digital_signature=True, content_commitment=False, key_encipherment=False, data_encipherment=False,
        key_agreement=False, key_cert_sign=True, crl_sign=False, encipher_only=False, decipher_only=False,
    )  # fmt: skip
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address(host))]), False)
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .add_extension(usage, critical=True)
        .add_extension(x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]), False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    cert_path, key_path = directory / "cert.pem", directory / "key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )
    key_path.chmod(0o600)
    return cert_path, key_path


#: The nginx configuration users copy (docs/deployment.md): the one this test runs.
DEPLOYMENT_DOC = Path(__file__).resolve().parents[2] / "docs" / "deployment.md"


def documented_nginx_block() -> str:
    """The first ``nginx`` code block of docs/deployment.md."""
    text = DEPLOYMENT_DOC.read_text()
    start = text.index("```nginx\n") + len("```nginx\n")
    return text[start : text.index("```", start)]


def nginx_conf(
    directory: Path, cert: Path, key: Path, *, viewer_tls: int, viewer: int, api_tls: int, api: int
) -> str:
    """The documented block with this test's certificate and ports (``viewer_tls`` -> the viewer,
    ``api_tls`` -> the REST API, on 127.0.0.1), in an nginx configuration that writes only under
    ``directory`` (pid, logs, temp files)."""
    block = documented_nginx_block()
    for placeholder, value in (
        ("listen 8443 ssl;", f"listen 127.0.0.1:{viewer_tls} ssl;"),
        ("listen 8444 ssl;", f"listen 127.0.0.1:{api_tls} ssl;"),
        ("proxy_pass http://127.0.0.1:8080;", f"proxy_pass http://127.0.0.1:{viewer};"),
        ("server 127.0.0.1:8000;", f"server 127.0.0.1:{api};"),
        ("/etc/ssl/console/NAME.crt", str(cert)),
        ("/etc/ssl/console/NAME.key", str(key)),
        ("server_name NAME;", "server_name 127.0.0.1;"),
    ):
        assert placeholder in block, f"docs/deployment.md's nginx block has no {placeholder!r}"
        block = block.replace(placeholder, value)
    assert "NAME" not in block and ":8080" not in block and ":8000" not in block, block
    # As root, nginx's workers would run as nobody, who cannot enter pytest's owner-only tmp directory.
    user = f"user {pwd.getpwuid(os.geteuid()).pw_name};\n" if os.geteuid() == 0 else ""
    d = directory
    return f"""{user}worker_processes 1;
pid {d}/nginx.pid;
error_log {d}/error.log warn;
events {{ worker_connections 256; }}

http {{
    access_log {d}/access.log;
    client_body_temp_path {d}/client_body;
    proxy_temp_path {d}/proxy;
    fastcgi_temp_path {d}/fastcgi;
    uwsgi_temp_path {d}/uwsgi;
    scgi_temp_path {d}/scgi;

{block}}}
"""


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@contextlib.contextmanager
def nginx(binary: str, directory: Path, conf: str, ports: tuple[int, ...]):
    """nginx in the foreground with ``conf``, once it listens on ``ports``; always stopped after."""
    conf_path = directory / "nginx.conf"
    conf_path.write_text(conf)
    cmd = [binary, "-p", str(directory), "-e", str(directory / "error.log"), "-c", str(conf_path),
           "-g", "daemon off;"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + NGINX_START_S
        while not all(_listening(p) for p in ports):
            if proc.poll() is not None:
                log = (directory / "error.log").read_text() if (directory / "error.log").exists() else ""
                pytest.fail(f"nginx exited with {proc.returncode}:\n{proc.stdout.read()}\n{log}")
            if time.monotonic() > deadline:
                pytest.fail(f"nginx did not listen on {ports} within {NGINX_START_S:g} s")
            time.sleep(0.1)
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(3)  # SIGQUIT: a graceful stop
            try:
                proc.wait(timeout=NGINX_STOP_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=NGINX_STOP_S)


@pytest.fixture(scope="module")
def proxied(tmp_path_factory):
    """A console with a users file behind nginx: ``(console, viewer_url, api_url, cert, otto's token, the
    proxy's directory)``."""
    binary = nginx_path()
    if binary is None:
        pytest.skip("nginx is not installed (apt-get install -y nginx)")
    directory = tmp_path_factory.mktemp("proxy")
    cert, key = self_signed(directory)
    users, otto_token = Users().add("otto", "operator", PASSPHRASE)
    save(users, directory / "users.toml")
    viewer_tls, api_tls = free_port(), free_port()
    viewer_url, api_url = f"https://127.0.0.1:{viewer_tls}", f"https://127.0.0.1:{api_tls}"
    settings = Settings(
        viewer_port=0, api_port=0, record=False, users_file=str(directory / "users.toml"),
        allowed_origins=(viewer_url,), public_api_url=api_url,
    )  # fmt: skip
    console = Console(settings, token="the-instructors-token").start()
    try:
        conf = nginx_conf(
            directory, cert, key, viewer_tls=viewer_tls, viewer=console.viewer.get_port(), api_tls=api_tls,
            api=console.api.port,
        )  # fmt: skip
        with nginx(binary, directory, conf, (viewer_tls, api_tls)):
            yield console, viewer_url, api_url, cert, otto_token, directory
    finally:
        console.stop()


def test_sign_in_and_drive_through_a_tls_proxy(proxied):
    console, viewer_url, api_url, cert, otto_token, directory = proxied
    with chromium() as browser:
        context = browser.new_context(ignore_https_errors=True, viewport=VIEWPORT)
        try:
            page = context.new_page()
            page.goto(viewer_url + "/")
            page.get_by_role("button", name="Sign in").wait_for(timeout=30_000)
            assert page.locator("#signin").get_attribute("action") == f"{api_url}/api/session"
            assert console.viewer.get_clients() == {}  # the form only: no websocket yet

            page.fill("#user", "otto")
            page.fill("#passphrase", PASSPHRASE)
            t0 = time.monotonic()
            page.get_by_role("button", name="Sign in").click()
            page.get_by_text("Controller", exact=True).wait_for(timeout=120_000)
            panel_s = time.monotonic() - t0
            assert page.url.rstrip("/") == viewer_url  # back on the console's page, through the proxy
            deadline = time.monotonic() + 30
            while len(console.viewer.get_clients()) < 1:
                assert time.monotonic() < deadline, "the page never opened the viewer's websocket"
                time.sleep(0.1)
            dismiss_software_webgl_warning(page)
            page.get_by_text("Signed in as otto", exact=False).wait_for(timeout=30_000)
            print(f"\nthrough the proxy: sign-in click to the console's panel {panel_s:.1f} s")

            cookies = {c["name"]: c for c in context.cookies()}
            session = cookies[f"console_session_{console.viewer.get_port()}"]
            assert session["secure"] and session["httpOnly"] and session["sameSite"] == "Lax"
            assert session["domain"] == "127.0.0.1"

            page.get_by_role("button", name="Take control").click()
            deadline = time.monotonic() + 20
            while (console.loop.snapshot()["lease"] or {}).get("user") != "otto":
                assert time.monotonic() < deadline, "taking control through the proxy never gave the lease"
                time.sleep(0.2)
            page.get_by_text("Release control", exact=True).wait_for(timeout=20_000)
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "console_through_tls_proxy.png"))

            auth = {"Authorization": f"Bearer {otto_token}"}
            trust = ssl.create_default_context(cafile=str(cert))
            with httpx.Client(base_url=api_url, verify=trust, headers=auth, timeout=10.0) as api:
                whoami = api.get("/api/whoami")
                assert whoami.status_code == 200, whoami.text
                assert whoami.json()["user"] == "otto"
                lease = api.get("/api/lease")
                assert lease.status_code == 200 and lease.json()["holder"]["user"] == "otto"
                signed = api.post("/api/session", json={"user": "otto", "passphrase": PASSPHRASE})
                assert signed.status_code == 200 and signed.json()["role"] == "operator"
                assert "secure" in signed.headers["set-cookie"].lower()
        finally:
            context.close()
    # nginx logs a websocket when it closes: the scene went through the proxy, not around it.
    log = (directory / "access.log").read_text()
    assert '"POST /api/session HTTP/1.1" 303' in log
    assert re.search(r'"GET / HTTP/1\.1" 101 [1-9]', log), log[-2000:]
