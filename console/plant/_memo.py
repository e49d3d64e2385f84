"""The last answer of a per-parameters constant table, kept by the parameters' identity.

The plants' float steps turn their parameters into per-joint constants every tick. Hashing the frozen
parameter objects costs more than the steps' arithmetic, so each step keeps only its last answer, reused
while it gets the very same parameter object (hashable means frozen with immutable fields, so identity is
a sound key) and equal extra arguments.
"""

from __future__ import annotations

from collections.abc import Callable


def last_by_identity(build: Callable[..., tuple]) -> Callable[..., tuple]:
    """``lookup(params, *key)``: ``build(params, *key)``, its last answer reused for the same ``params``
    object and an equal ``key``; () where ``build`` raises TypeError (array-valued parameters, a sweep)."""
    last: list = [None, None, ()]

    def lookup(params, *key) -> tuple:
        if last[0] is params and last[1] == key:
            return last[2]
        try:
            value = build(params, *key)
        except TypeError:
            return ()
        last[0], last[1], last[2] = params, key, value
        return value

    return lookup
