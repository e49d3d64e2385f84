"""Device link URLs: ``sim``, ``udp://HOST:PORT``, ``itp://HOST:PORT[?arm=0|1&bind=PORT&feedback=none]``.

Checked once at the edge (the CLI), so a typo is a clear error before any process starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

SCHEMES = ("udp", "itp")
#: Query options each scheme accepts (``bind``: local port to send from, for peers that answer a fixed port).
OPTIONS = {"udp": {"bind"}, "itp": {"arm", "bind", "feedback"}}


@dataclass(frozen=True)
class LinkUrl:
    scheme: str  # "sim", "udp" or "itp"
    host: str = ""
    port: int = 0
    arm: int = 0
    bind_port: int = 0
    feedback: bool = True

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
    return LinkUrl(parts.scheme, host, port, int(arm), int(bind), feedback != "none")
