"""Run the API with uvicorn in a background thread, and stop it cleanly.

The port is bound here, before uvicorn starts, and the bound socket is handed to it: a busy port is a clear
:class:`PortInUseError` at start (never a silent move to another port, never a race between a check and
the real bind). Stopping sets ``Server.should_exit``, which lets uvicorn finish in-flight requests, run the
app's shutdown and close the socket; the thread is then joined.
"""

from __future__ import annotations

import errno
import gc
import os
import socket
import threading
import time

import uvicorn

from console.sim import cpus

#: How long ``stop`` waits for in-flight requests before uvicorn drops them.
GRACEFUL_S = 2.0
#: Niceness of the server thread (and of the worker threads it starts, which inherit it): scripts are
#: best effort, the 1 kHz loop process is not, so under a flood of requests the scheduler favours the loop.
SERVER_NICE = 5


def freeze_startup_objects() -> None:
    """Move every object alive now (modules, the app, its routes and models) out of the collector's reach.

    For a process that serves until it exits (``serve``, a benchmark), once everything is started. A full
    collection walks every tracked object; in a console process that is a few hundred thousand of them,
    20-40 ms with the event loop stopped, which under 50 polling clients put each of them 20-40 ms behind.
    Objects made after this are collected as before; frozen ones are only ever freed by their reference
    counts (``gc.freeze``, meant for long-lived servers), so an app frozen here and dropped later (a test's)
    would stay in memory: :class:`ApiServer` does not call this, its owner does.
    """
    gc.collect()
    gc.freeze()


class PortInUseError(OSError):
    pass


def bind(host: str, port: int) -> socket.socket:
    """A listening-ready TCP socket on ``host:port`` (port 0: any free port)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # proto must say TCP: asyncio sets TCP_NODELAY on accepted connections only for IPPROTO_TCP sockets,
    # and without it Nagle plus delayed ACKs add ~40 ms to every keep-alive request.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    # SO_REUSEADDR only skips TIME_WAIT left by a previous run; a live listener still makes bind fail.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise PortInUseError(
                exc.errno, f"{host}:{port} is already in use (another console running?); choose another port"
            ) from exc
        raise
    sock.set_inheritable(True)
    return sock


class ApiServer:
    """``ApiServer(app, host, port).start()`` ... ``.stop()``; also a context manager."""

    def __init__(
        self, app, host: str = "127.0.0.1", port: int = 8000, *, log_level: str = "warning", avoid_cpu=None
    ):
        self.app = app
        #: The loop process's CPU (:attr:`console.sim.client.LoopClient.cpu`): the server thread keeps off it.
        self.avoid_cpu = avoid_cpu
        self.host = host
        self.port = port
        self.log_level = log_level
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> ApiServer:
        self._sock = bind(self.host, self.port)
        self.port = self._sock.getsockname()[1]
        from console.api import estop_first

        config = uvicorn.Config(
            self.app,
            http=estop_first.for_app(self.app) or "auto",  # the e-stop ahead of queued requests
            log_level=self.log_level,
            # uvicorn annotates an int but hands it to asyncio.timeout(), which takes any number of seconds.
            timeout_graceful_shutdown=GRACEFUL_S,  # type: ignore[arg-type]
            access_log=False,  # scripts poll at 100 Hz: an access line each would swamp the terminal
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._run, name="console-api", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if self._error is not None or not self._thread.is_alive():
                self.stop()
                raise RuntimeError(f"the API server failed to start: {self._error!r}")
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"the API server did not start within {timeout_s:g} s")
            time.sleep(0.01)
        return self

    def _run(self) -> None:
        try:
            # Linux keeps a niceness per thread: this lowers the server, not the process that owns it.
            tid = threading.get_native_id()
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + SERVER_NICE))
        except (AttributeError, OSError):
            pass
        cpus.keep_off(self.avoid_cpu)
        try:
            assert self._server is not None and self._sock is not None  # start() made both first
            self._server.run(sockets=[self._sock])
        except BaseException as exc:  # reported by start(); a thread cannot raise into its caller
            self._error = exc

    def stop(self, timeout_s: float = 5.0) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> ApiServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
