"""Small socket helpers shared by the servers: a busy port is a clear error, never a silent move."""

from __future__ import annotations

import socket


class PortBusyError(OSError):
    def __init__(self, host: str, port: int, what: str):
        super().__init__(
            f"{what} port {port} on {host} is already in use; choose another with the option "
            f"for it or stop the program holding it"
        )
        self.host = host
        self.port = port


def check_port_free(host: str, port: int, what: str = "TCP") -> None:
    """Raise :class:`PortBusyError` if ``host:port`` cannot be bound right now (port 0 is always free)."""
    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        # As the servers do: a port in TIME_WAIT is free, a listening one is not.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise PortBusyError(host, port, what) from exc


def free_port(host: str = "127.0.0.1") -> int:
    """A port that was free a moment ago (tests)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
