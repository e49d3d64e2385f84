"""One ``APIRouter`` per resource; :mod:`console.api.app` mounts them under ``/api``."""

#: Answers every protected route may give besides its own (documented so clients and fuzzers expect them).
PROTECTED_RESPONSES: dict = {
    401: {"description": "Missing or wrong bearer token."},
    503: {"description": "The loop is not running or not answering."},
}

#: How long a handler waits for the loop to answer a command: it answers within a tick (1 ms) when
#: healthy, so a wait this long means it is stuck.
CALL_TIMEOUT_S = 1.0
