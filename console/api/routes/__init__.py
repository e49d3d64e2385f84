"""One ``APIRouter`` per resource; :mod:`console.api.app` mounts them under ``/api``."""

#: Answers every protected route may give besides its own (documented so clients and fuzzers expect them).
PROTECTED_RESPONSES: dict = {
    401: {"description": "Missing or wrong bearer token."},
    503: {"description": "The loop is not running or not answering."},
}
