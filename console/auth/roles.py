"""The three roles and who a command comes from.

``observer`` sees everything and changes nothing but the e-stop; ``operator`` moves the master and the
camera, clutches, enables and e-stops while holding the control lease (and tunes the controller when the
live config's ``operators_may_tune`` allows); ``instructor`` does everything, including configuration,
safety bounds and granting or taking the lease.
"""

from __future__ import annotations

from dataclasses import dataclass

ROLES = ("observer", "operator", "instructor")
_RANK = {role: i for i, role in enumerate(ROLES)}


def role_error(role: object) -> str | None:
    """Why ``role`` is not a role, or None."""
    return None if role in _RANK else f"unknown role {role!r}; the roles: {', '.join(ROLES)}"


def at_least(role: str, needed: str) -> bool:
    """Whether ``role`` may do what ``needed`` may."""
    return _RANK.get(role, -1) >= _RANK[needed]


@dataclass(frozen=True)
class Actor:
    """Who sent a command: the user, their role, and through what (``browser #3``, ``rest``, ``cli``).
    ``client`` names one connection (a browser's viser client id) when the lease belongs to it alone."""

    user: str
    role: str
    via: str = "rest"
    client: int | None = None

    def to_json(self) -> dict:
        return {"user": self.user, "role": self.role, "via": self.via}

    def same_holder(self, other: Actor | None) -> bool:
        """Whether ``other`` holds what this actor would: the same user through the same connection."""
        return other is not None and (self.user, self.via, self.client) == (
            other.user,
            other.via,
            other.client,
        )

    def __str__(self) -> str:
        return f"{self.user} ({self.role}, {self.via})"
