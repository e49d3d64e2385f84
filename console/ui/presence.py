"""Who is connected and who drives: a line in the Teleoperation tab and notices to the browsers concerned.

Without sign-in, every page may drive, one at a time (:mod:`console.ui.handle`): each browser is told its
number when it connects; the line lists the browsers and the driver; a browser whose drag was refused is
told who drives, and a driver that another browser replaced is told so. With sign-in (``signed``) the
control lease says who drives (:mod:`console.ui.control_lease`): a browser is told to take control first,
and a refused drag is told that it needs the lease.
"""

from __future__ import annotations

import time

import viser

from console.ui.handle import HandleGizmo

#: Notices close by themselves after this long (s).
NOTICE_S = 6.0


class Presence:
    def __init__(self, server: viser.ViserServer, gizmo: HandleGizmo, signed: bool = False):
        self.server = server
        self.gizmo = gizmo
        self.signed = signed
        self.markdown = server.gui.add_markdown(self.text())
        self._shown = time.monotonic()
        gizmo.on_refused = self._refused
        gizmo.on_driver = self._new_driver

        @server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            self._tell(client.client_id, f"This is browser #{client.client_id}", self._how_to_drive())
            self.refresh()

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            gizmo.forget(client.client_id)
            self.refresh()

    def text(self) -> str:
        ids = sorted(self.server.get_clients())
        driver = self.gizmo.driver
        since = self.gizmo.driver_since
        who = "nobody yet" if driver is None else f"#{driver}"
        if driver is not None and since is not None:
            who += f" (for {time.monotonic() - since:.0f} s)"
        listed = ", ".join(f"#{i}" for i in ids) or "none"
        return f"*Browsers: {listed} · driving the master: {who}*"

    def refresh(self) -> None:
        self._shown = time.monotonic()
        text = self.text()
        if text != self.markdown.content:
            self.markdown.content = text

    def tick(self) -> None:
        """Refresh the line about once a second (the driver's time counts up)."""
        if time.monotonic() - self._shown >= 1.0:
            self.refresh()

    def _tell(self, client_id: int | None, title: str, body: str) -> None:
        client = self.server.get_clients().get(client_id) if client_id is not None else None
        if client is not None:
            client.add_notification(title, body, auto_close_seconds=NOTICE_S)

    def _how_to_drive(self) -> str:
        if self.signed:
            return ("One person drives at a time, the one holding control: see the Control box (operators "
                    "take control there; observers watch).")  # fmt: skip
        return ("Every page may drive the master, one at a time: the one that grabs the gizmo while nobody "
                "else holds it.")  # fmt: skip

    def _refused(self, who: int | None, driver: int | None) -> None:
        if self.signed or driver is None:
            self._tell(who, "Not driving", "Your drag moves nothing: take control in the Control box first.")
            return
        body = f"Browser #{driver} holds the master; your drag moves nothing until it lets go."
        self._tell(who, "Another browser drives", body)

    def _new_driver(self, previous: int | None, new: int | None) -> None:
        self.refresh()
        if previous is not None:
            body = "Your drags move the master again once you grab the gizmo while nobody else holds it."
            self._tell(previous, f"Browser #{new} drives now", body)
