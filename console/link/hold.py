"""The hold switch every linked device has: the loop holds a device (a stall, a pause, a lost link) and only
an explicit Enable lets it move again."""

from __future__ import annotations


class HoldSwitch:
    """``hold()`` until ``enable()``; ``held`` says which. A device sets ``_hold_requested`` at start."""

    _hold_requested: bool = False

    def enable(self) -> None:
        """Allow the device to move again (it still waits for the link, and a slave for its capture)."""
        self._hold_requested = False

    def hold(self) -> None:
        """Keep the device holding (outputs off, the remote master's motion ignored) until :meth:`enable`."""
        self._hold_requested = True

    @property
    def held(self) -> bool:
        """Held by :meth:`hold` and not yet enabled again."""
        return self._hold_requested
