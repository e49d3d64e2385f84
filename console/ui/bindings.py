"""Two-way bindings between GUI widgets and fields of the loop's live config.

A widget change from a browser (or from code) becomes a ``PatchConfig`` sent with ``loop.call``; a rejected
patch shows a notification and the widget falls back to the loop's value. In the other direction the
publisher hands every snapshot's config to :meth:`ConfigBindings.sync`, which sets the widgets whose value
differs (a change made from another browser or the REST API), so every browser shows what the loop runs.

Two guards keep the directions from feeding each other:

- widget values set by :meth:`sync` run the widget's callbacks synchronously on the publisher thread
  (viser does so for values set from code); a thread-local flag makes those callbacks return without
  sending anything;
- after a change is sent, the widget is *pending*: sync leaves it alone until the loop's config shows the
  sent value or :data:`PENDING_S` passes, so an older snapshot does not yank a slider back mid-drag;
- viser stores a browser's value before its callback runs on the pool: a widget whose value differs from
  the last one sync set or sent, and that changed within :data:`PENDING_S`, has a callback on its way,
  so sync leaves that one alone too.

viser runs browser callbacks on a thread pool, so two events of one slider can race. The send happens under
the binding's lock and reads the widget's *current* value, so whichever callback sends last sends the
latest value.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import viser

from console.sim.client import LoopError
from console.sim.commands import PatchConfig

#: A sent value keeps its widget out of sync for at most this long when the loop never shows it (s).
PENDING_S = 1.0
#: How long a rejection notification stays up (s).
NOTIFY_S = 6.0


def get_path(config: dict, path: tuple[str, ...]) -> Any:
    value: Any = config
    for key in path:
        value = value[key]
    return value


def patch_for(path: tuple[str, ...], value: Any) -> dict:
    patch: Any = value
    for key in reversed(path):
        patch = {key: patch}
    return patch


def same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, int | float):
        return a == b
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-9)


@dataclass
class Binding:
    handle: Any
    path: tuple[str, ...]
    to_gui: Callable[[Any], Any]
    to_cfg: Callable[[Any], Any]
    lock: threading.Lock = field(default_factory=threading.Lock)
    pending: tuple[Any, float] | None = None
    callback: Callable | None = None
    known: Any = None  # the widget value last set by sync or sent to the loop


class ConfigBindings:
    def __init__(self, server: viser.ViserServer, loop, *, timeout_s: float = 2.0, sign=None):
        self._server = server
        self._loop = loop
        #: ``sign(command, client)``: the command as that browser sends it (signed with who it is, when the
        #: console signs browsers in; :class:`console.ui.control_lease.Signer`).
        self._sign = sign if sign is not None else (lambda command, _client: command)
        self._timeout_s = timeout_s
        self._bindings: list[Binding] = []
        self._list_lock = threading.Lock()
        self._local = threading.local()
        #: The last rejection (field, message), for tests and logs.
        self.last_error: tuple[str | None, str] | None = None

    # building ---------------------------------------------------------------------------------------
    def bind(
        self,
        handle,
        path: tuple[str, ...],
        *,
        to_gui: Callable[[Any], Any] = lambda v: v,
        to_cfg: Callable[[Any], Any] = lambda v: v,
    ) -> Binding:
        b = Binding(handle, path, to_gui, to_cfg, known=handle.value)

        def on_update(event: viser.GuiEvent) -> None:
            if self.syncing:
                return
            self.send(b, event.client)

        b.callback = on_update
        handle.on_update(on_update)
        with self._list_lock:
            self._bindings.append(b)
        return b

    def unbind(self, binding: Binding) -> None:
        with self._list_lock:
            self._bindings = [b for b in self._bindings if b is not binding]

    # widget -> loop ---------------------------------------------------------------------------------
    def send(self, b: Binding, client: viser.ClientHandle | None) -> bool:
        with b.lock:
            b.known = b.handle.value
            value = b.to_cfg(b.known)
            b.pending = (value, time.monotonic() + PENDING_S)
            try:
                command = self._sign(PatchConfig(patch_for(b.path, value)), client)
                self._loop.call(command, timeout_s=self._timeout_s)
            except LoopError as exc:
                b.pending = None  # the next sync puts the loop's value back
                self.notify(client, exc.field, str(exc))
                return False
        return True

    def call(self, command, client: viser.ClientHandle | None) -> bool:
        """Send any command that wants an answer; notify on rejection. For buttons."""
        try:
            self._loop.call(self._sign(command, client), timeout_s=self._timeout_s)
        except LoopError as exc:
            self.notify(client, exc.field, str(exc))
            return False
        return True

    def ask(
        self, command, client: viser.ClientHandle | None, quiet: bool = False
    ) -> tuple[Any, LoopError | None]:
        """:meth:`call`, with the loop's answer: ``(answer, None)``, or ``(None, the rejection)`` once that
        browser has been told (``quiet``: not told, the caller says it its own way)."""
        try:
            return self._loop.call(self._sign(command, client), timeout_s=self._timeout_s), None
        except LoopError as exc:
            if not quiet:
                self.notify(client, exc.field, str(exc))
            return None, exc

    def notify(self, client: viser.ClientHandle | None, field_name: str | None, message: str) -> None:
        self.last_error = (field_name, message)
        # A change from code has no browser to tell: tell every browser.
        clients = [client] if client is not None else list(self._server.get_clients().values())
        title = f"Rejected: {field_name}" if field_name else "Rejected"
        for c in clients:
            try:
                c.add_notification(title, message, color="red", auto_close_seconds=NOTIFY_S)
            except Exception:
                pass  # a browser that just left

    # loop -> widget ---------------------------------------------------------------------------------
    @property
    def syncing(self) -> bool:
        return getattr(self._local, "syncing", False)

    @contextmanager
    def quiet(self):
        """Set widget values without sending them to the loop (this thread only)."""
        previous = self.syncing
        self._local.syncing = True
        try:
            yield
        finally:
            self._local.syncing = previous

    def sync(self, config: dict) -> int:
        """Set every widget whose value differs from ``config``; returns how many changed."""
        now = time.monotonic()
        changed = 0
        with self._list_lock:
            bindings = list(self._bindings)
        with self.quiet():
            for b in bindings:
                if not b.lock.acquire(blocking=False):
                    continue  # a send is in flight: its answer decides
                try:
                    changed += self._sync_one(b, config, now)
                finally:
                    b.lock.release()
        return changed

    def _sync_one(self, b: Binding, config: dict, now: float) -> int:
        try:
            value = get_path(config, b.path)
        except (KeyError, TypeError):
            return 0
        if b.pending is not None:
            sent, deadline = b.pending
            if not (same(sent, value) or now > deadline):
                return 0
            b.pending = None
        current = b.handle.value
        if not same(current, b.known) and time.time() - b.handle.update_timestamp < PENDING_S:
            return 0  # a browser change whose callback has not run yet
        gui = b.to_gui(value)
        changed = 0
        if not same(current, gui):
            b.handle.value = gui
            changed = 1
        b.known = b.handle.value
        return changed
