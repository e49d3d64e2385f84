"""Signed-in browsers: each one's commands signed with who sent them, and the control lease in the panel.

When the console signs browsers in (:mod:`console.ui.signin_gate`), :class:`Signer` knows each connected
browser's actor and signs what it sends (``Signed``: the loop checks the role and the lease, and records who
did it, :mod:`console.sim.lease`). :class:`LeasePanel` gives every browser a "Control" box of its own: who it
is signed in as, who drives (since when) and who watches, and a button to take the control lease, give it
back, or (instructors) take it over or give it to another signed-in browser. The master's gizmo is drawn only
for the browser that may drive (the lease's holder; an instructor while nobody holds it). The holder's lease
is renewed every second while its page is open; a page that closes gives it back, and the robot then holds
until the next holder enables it. A browser whose lease was taken over is told so.

The controls that drive the robot (Enable, Reset, the clutch, and the camera's pedal and joints) are in each
browser's Control box too, not in the shared panel: disabled, with the reason beside them, for a browser that
may not drive now (an observer; an operator without the lease; anyone while another holds it). viser's panel
is one for every browser, so its other controls (the configuration, the camera's mode and optics) cannot be
disabled for one browser alone: the loop refuses what a browser may not do, the change snaps back, and that
browser is told why.
"""

from __future__ import annotations

import functools
import threading
import time
from dataclasses import dataclass, replace
from typing import Any

import viser

from console.auth.roles import Actor, at_least
from console.sim.client import LoopError
from console.sim.commands import GrantLease, ReleaseLease, Signed, TakeLease
from console.ui.camera_panel import CameraDrive
from console.ui.panels import CLUTCH_HINT, CLUTCH_LABELS, drive_command
from console.ui.scene import hide_for
from console.ui.signin_gate import CURRENT_ACTOR, SIGNIN_PATH

#: A browser whose actor is not known (should not happen behind the gate) may only watch.
UNKNOWN = Actor("unknown", "observer", "browser")
#: Seconds between renewals of a browser's lease, and between refreshes of the Control boxes.
RENEW_S = 1.0
REFRESH_S = 0.5
NOTICE_S = 8.0


class Signer:
    """Each browser's actor, and its commands signed (``enabled`` False: commands go as they are)."""

    def __init__(self, server: viser.ViserServer, enabled: bool):
        self.enabled = enabled
        self.actors: dict[int, Actor] = {}
        if not enabled:
            return

        @server.on_client_connect
        async def _(client: viser.ClientHandle) -> None:
            # async: run in the task of this websocket's messages, where CURRENT_ACTOR is its actor.
            actor = CURRENT_ACTOR.get() or UNKNOWN
            self.actors[client.client_id] = replace(actor, via=f"browser #{client.client_id}",
                                                    client=client.client_id)  # fmt: skip

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            self.actors.pop(client.client_id, None)

    def actor(self, client_id: int | None) -> Actor | None:
        if not self.enabled or client_id is None:
            return None
        return self.actors.get(client_id, replace(UNKNOWN, via=f"browser #{client_id}", client=client_id))

    def refuses(self, client, role: str, what: str) -> bool:
        """Whether browser ``client`` lacks ``role`` for ``what`` (then it is told why); never when the
        console does not sign browsers in. For the panel's actions that do not go to the loop as commands
        (reconstruction jobs, recordings), which the REST API checks by route."""
        client_id = client if isinstance(client, int) or client is None else client.client_id
        actor = self.actor(client_id)
        if actor is None or at_least(actor.role, role):
            return False
        if client is not None and not isinstance(client, int):
            body = f"{what} needs the {role} role; you are {actor.role}."
            client.add_notification(f"Rejected: {what}", body, color="red", auto_close_seconds=NOTICE_S)
        return True

    def sign(self, command, client) -> object:
        """``command`` as browser ``client`` (a ClientHandle, its id, or None: the console) sends it."""
        client_id = client if isinstance(client, int) or client is None else client.client_id
        actor = self.actor(client_id)
        return command if actor is None else Signed(actor, command)


def may_drive(actor: Actor | None, lease: dict | None) -> bool:
    """Whether ``actor`` may move the master now (None: the console does not sign browsers in)."""
    if actor is None:
        return True
    if lease is None:
        return at_least(actor.role, "instructor")
    return holds(actor, lease)


def drive_refusal(actor: Actor, lease: dict | None) -> str | None:
    """Why ``actor``'s browser may not drive now (its Control box shows it), or None if it may."""
    if not at_least(actor.role, "observer"):
        return "Guests watch: sign in first."
    if not at_least(actor.role, "operator"):
        return "Observers watch: driving needs the operator role."
    if may_drive(actor, lease):
        return None
    if lease is None:
        return "Take control to drive."
    if at_least(actor.role, "instructor"):
        return f"{lease['user']} has control: take over to drive."
    return f"{lease['user']} has control: the robot is theirs until they release it."


def holds(actor: Actor, lease: dict | None) -> bool:
    """Whether ``lease`` (the snapshot's holder) is ``actor``'s: the same user through the same channel."""
    return _who(lease) == (actor.user, actor.via)


#: The grant dropdown's one option when no other browser may take the lease.
NOBODY_ELSE = "(no other browser may drive)"


@dataclass
class _Box:
    """One browser's Control box: its text, the lease button, the driving buttons with the reason they are
    off, and (instructors) the grant dropdown and its button."""

    markdown: Any
    button: Any
    drive: dict
    reason: Any
    give: Any = None
    give_button: Any = None
    camera: CameraDrive | None = None


class LeasePanel:
    """Every signed-in browser's Control box (see the module)."""

    def __init__(self, server: viser.ViserServer, loop, signer: Signer, bindings, gizmo_node: str):
        #: The snapshot's camera (None: the loop has no camera arm, and the boxes have no camera drive).
        self._camera: dict | None = (loop.snapshot() or {}).get("camera")
        self.server = server
        self.loop = loop
        self.signer = signer
        self.bindings = bindings
        self.gizmo_node = gizmo_node
        self.boxes: dict[int, _Box] = {}  # each browser's Control box, by its client id
        self._clutched = False
        self._hidden: dict[int, list] = {}  # client id -> the frames hiding the gizmo there
        self._lease: dict | None = None
        self._shown = 0.0
        self._renewed = 0.0
        self._lock = threading.Lock()

        @server.on_client_connect
        async def _(client: viser.ClientHandle) -> None:
            # After the signer's (registered first, awaited in order): the new browser's box at once.
            self._shown = 0.0
            self.refresh()

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            self.boxes.pop(client.client_id, None)
            self._hidden.pop(client.client_id, None)
            held = self._lease
            if held is not None and held.get("via") == f"browser #{client.client_id}":
                actor = Actor(held["user"], held["role"], held["via"], client.client_id)
                try:
                    self.loop.call(Signed(actor, ReleaseLease("the browser left")))
                except LoopError:
                    pass

    def tick(self, snap: dict) -> None:
        """Each frame: notice a new holder, renew this console's browser's lease, refresh the boxes."""
        lease = snap.get("lease")
        self._clutched = snap.get("mode") == "clutched"
        self._camera = snap.get("camera") or self._camera
        if _who(lease) != _who(self._lease):
            self._changed(self._lease, lease)
        self._lease = lease
        now = time.monotonic()
        if lease is not None and now - self._renewed >= RENEW_S:
            self._renewed = now
            self._renew(lease)
        if now - self._shown >= REFRESH_S:
            self._shown = now
            self.refresh()

    def refresh(self) -> None:
        # The publisher's thread and a connecting browser's callback both refresh: one at a time, or a
        # browser could get two boxes.
        with self._lock:
            self._refresh()

    def _refresh(self) -> None:
        clients = self.server.get_clients()
        watching = ", ".join(sorted({str(a.user) for a in self.signer.actors.values()})) or "nobody"
        for client_id, client in clients.items():
            actor = self.signer.actor(client_id)
            if actor is None:
                continue
            box = self.boxes.get(client_id)
            if box is None:
                box = self.boxes[client_id] = self._box(client, actor)
            text, label, disabled = self._state(actor, watching)
            if box.markdown.content != text:
                box.markdown.content = text
            if box.button.label != label or box.button.disabled != disabled:
                box.button.label, box.button.disabled = label, disabled
            refusal = drive_refusal(actor, self._lease)
            _show_drive(box.drive, box.reason, refusal, self._clutched)
            if box.camera is not None and self._camera is not None:
                box.camera.set_disabled(refusal is not None)
                box.camera.sync(self._camera)
            if box.give is not None:
                self._show_grantees(box, client_id)
            self._gizmo_for(client, may_drive(actor, self._lease))

    # parts -------------------------------------------------------------------------------------------
    def _box(self, client: viser.ClientHandle, actor: Actor) -> _Box:
        gui = client.gui
        give = give_button = None
        with gui.add_folder("Control"):
            markdown = gui.add_markdown("")
            button = gui.add_button("Take control")
            drive = {
                "enable": gui.add_button("Enable", hint="Resume motion after a hold (re-aligns the master)"),
                "reset": gui.add_button("Reset", hint="Home the robot and clear an e-stop"),
                "clutch": gui.add_button(CLUTCH_LABELS[False], hint=CLUTCH_HINT),
            }
            reason = gui.add_markdown("")
            camera = None
            if self._camera is not None:  # the scope's pedal and joints: moving the camera is driving too
                with gui.add_folder("Camera", expand_by_default=False):
                    camera = CameraDrive(gui, self.bindings, self._camera)
            if at_least(actor.role, "instructor"):  # an instructor grants the lease
                give = gui.add_dropdown(
                    "Give control to",
                    (NOBODY_ELSE,),
                    hint="Another signed-in browser "
                    "that may drive: it gets the lease, the robot holds until it enables",
                )
                give_button = gui.add_button("Give control", disabled=True)  # fmt: skip
            if at_least(actor.role, "observer"):
                gui.add_markdown("[Sign out](/signout)")
            else:  # a guest of --open-viewing
                gui.add_markdown(f"[Sign in]({SIGNIN_PATH}) to e-stop, or to drive with a role that may.")

        @button.on_click
        def _(_event) -> None:
            self._press(client.client_id)

        for name, handle in drive.items():
            handle.on_click(functools.partial(self._drive, client.client_id, name))
        box = _Box(markdown, button, drive, reason, give, give_button, camera)
        if give_button is not None:
            give_button.on_click(functools.partial(self._give, client.client_id, box))
        return box

    def _grantees(self, client_id: int) -> dict[str, Actor]:
        """The other signed-in browsers that may hold the lease, by their label in the dropdown."""
        return {
            f"{a.user} ({a.role}, {a.via})": a
            for cid, a in sorted(self.signer.actors.items())
            if cid != client_id and at_least(a.role, "operator") and not holds(a, self._lease)
        }

    def _show_grantees(self, box: _Box, client_id: int) -> None:
        options = tuple(self._grantees(client_id)) or (NOBODY_ELSE,)
        if tuple(box.give.options) != options:
            box.give.options = options
        disabled = options == (NOBODY_ELSE,)
        if box.give_button.disabled != disabled:
            box.give_button.disabled = disabled

    def _give(self, client_id: int, box: _Box, _event=None) -> None:
        """An instructor's "Give control": the lease to the browser chosen in the dropdown."""
        to = self._grantees(client_id).get(str(box.give.value))
        client = self.server.get_clients().get(client_id)
        if to is None:
            self.bindings.notify(client, None, "that browser is gone or may not drive: choose another")
            return
        self.bindings.call(GrantLease(to.user, to.role, to.via, to.client), client)

    def _state(self, actor: Actor, watching: str) -> tuple[str, str, bool]:
        lease = self._lease
        me = f"Signed in as **{actor.user}** ({actor.role}, {actor.via})."
        if lease is None:
            drives = "Nobody holds control: the robot holds."
        else:
            since = time.strftime("%H:%M:%S", time.localtime(float(lease.get("since_unix_s", 0.0))))
            drives = f"Control: **{lease['user']}** ({lease['role']}, {lease['via']}) since {since}."
        text = f"{me}  \n{drives}  \nSigned in: {watching}."
        if not at_least(actor.role, "observer"):
            return text + "  \nGuests watch: they may not even e-stop.", "Take control", True
        if not at_least(actor.role, "operator"):
            return text + "  \nObservers watch; the e-stop is theirs too.", "Take control", True
        if holds(actor, lease):
            return text, "Release control", False
        if lease is None:
            return text, "Take control", False
        if at_least(actor.role, "instructor"):
            return text, f"Take over from {lease['user']}", False
        return text, "Take control (held)", True

    def _press(self, client_id: int) -> None:
        actor = self.signer.actor(client_id)
        if actor is None:
            return
        lease = self._lease
        if holds(actor, lease):
            command: object = ReleaseLease("released in the browser")
        else:
            command = TakeLease(take_over=lease is not None)
        self.bindings.call(command, self.server.get_clients().get(client_id))  # signed by the bindings

    def _drive(self, client_id: int, name: str, _event=None) -> None:
        """A Control box's Enable, Reset or clutch (pressed while clutched: re-engage), signed as its
        browser: the loop refuses it, and the browser is told, if that browser may not drive."""
        self.bindings.call(drive_command(name, self._clutched), self.server.get_clients().get(client_id))

    def _renew(self, lease: dict) -> None:
        for actor in list(self.signer.actors.values()):
            if holds(actor, lease):
                # Sent, not called: a busy loop's slow answer must not cost the holder its lease.
                self.loop.send(Signed(actor, TakeLease()))
                return

    def _gizmo_for(self, client: viser.ClientHandle, drive: bool) -> None:
        hidden = self._hidden.get(client.client_id)
        if drive and hidden:
            for frame in hidden:
                frame.remove()
            self._hidden[client.client_id] = []
        elif not drive and not hidden:
            self._hidden[client.client_id] = hide_for(client, (self.gizmo_node,))

    def _changed(self, old: dict | None, new: dict | None) -> None:
        clients = self.server.get_clients()
        for client_id, actor in self.signer.actors.items():
            client = clients.get(client_id)
            if client is None:
                continue
            if holds(actor, old) and new is not None:
                body = f"{new['user']} ({new['role']}) drives now; the robot held when control changed hands."
                client.add_notification("Control taken over", body, auto_close_seconds=NOTICE_S)
            elif holds(actor, new):
                client.add_notification("You have control", "Press Enable to move the robot.",
                                        auto_close_seconds=NOTICE_S)  # fmt: skip


def _show_drive(drive: dict, reason, refusal: str | None, clutched: bool) -> None:
    """A Control box's driving buttons: disabled with ``refusal`` shown beside them, or enabled."""
    disabled = refusal is not None
    for handle in drive.values():
        if handle.disabled != disabled:
            handle.disabled = disabled
    label = CLUTCH_LABELS[clutched]
    if drive["clutch"].label != label:
        drive["clutch"].label = label
    text = "" if refusal is None else f"*Driving controls off: {refusal}*"
    if reason.content != text:
        reason.content = text


def _who(lease: dict | None) -> tuple | None:
    return None if lease is None else (lease.get("user"), lease.get("via"))
