"""Device link URLs: ``sim``, ``udp://HOST:PORT[?bind=PORT&key_file=PATH]``,
``itp://HOST:PORT[?arm=0|1&bind=PORT&feedback=none]``.

``key_file`` names the shared key of an authenticated udp link (console.link.wire: hex digits or raw bytes,
at least 16); the Raven II's ITP has its own, unauthenticated wire format and takes none.

Checked once at the edge (the CLI), so a typo is a clear error before any process starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from urllib.parse import parse_qs, urlsplit

SCHEMES = ("udp", "itp")
#: Query options each scheme accepts (``bind``: local port to send from, for peers that answer a fixed port).
OPTIONS = {"udp": {"bind", "key_file"}, "itp": {"arm", "bind", "feedback"}}


@dataclass(frozen=True)
class LinkUrl:
    scheme: str  # "sim", "udp" or "itp"
    host: str = ""
    port: int = 0
    arm: int = 0
    bind_port: int = 0
    feedback: bool = True
    key: bytes | None = field(default=None, repr=False)  # the link's shared key (udp, from key_file)

    def __str__(self) -> str:
        return "sim" if self.scheme == "sim" else f"{self.scheme}://{self.host}:{self.port}"


def parse_link_url(text: str) -> LinkUrl:
    """Parse and validate a device URL; ``ValueError`` with a message fit for the command line."""
    if text == "sim":
        return LinkUrl("sim")
    parts = urlsplit(text)
    if parts.scheme not in SCHEMES:
        raise ValueError(f"{text!r}: expected sim, udp://HOST:PORT or itp://HOST:PORT")
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:  # a port that is not a number or out of range
        raise ValueError(f"{text!r}: {exc}") from None
    if not host or port is None:
        raise ValueError(f"{text!r}: needs a host and a port, e.g. {parts.scheme}://127.0.0.1:5005")
    if port == 0:
        raise ValueError(f"{text!r}: port 0 is not a device's port")
    if parts.path not in ("", "/"):
        raise ValueError(f"{text!r}: unexpected path {parts.path!r}")
    query = parse_qs(parts.query, keep_blank_values=True, strict_parsing=False)
    unknown = set(query) - OPTIONS[parts.scheme]
    if unknown:
        allowed = ", ".join(sorted(OPTIONS[parts.scheme]))
        raise ValueError(f"{text!r}: unknown option {', '.join(sorted(unknown))} (allowed: {allowed})")
    opts = {k: v[-1] for k, v in query.items()}
    arm = opts.get("arm", "0")
    if arm not in ("0", "1"):
        raise ValueError(f"{text!r}: arm must be 0 or 1")
    bind = opts.get("bind", "0")
    if not bind.isdigit() or not 0 <= int(bind) <= 65535:
        raise ValueError(f"{text!r}: bind must be a port number")
    feedback = opts.get("feedback", "v_struct")
    if feedback not in ("v_struct", "none"):
        raise ValueError(f"{text!r}: feedback must be v_struct or none")
    key = None
    if "key_file" in opts:
        from console.link.wire import load_key

        key = load_key(opts["key_file"])  # ValueError saying what is wrong with it
    return LinkUrl(parts.scheme, host, port, int(arm), int(bind), feedback != "none", key)
