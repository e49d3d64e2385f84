"""The one error type of the vision package, and reading its small JSON inputs."""

from __future__ import annotations

import json
from pathlib import Path


class ReconstructionError(ValueError):
    """Input that cannot give a trustworthy surface (unreadable or mismatched images, no texture, no parallax,
    motion along the optical axis, too few matches). The message says what is wrong and what would help."""


def read_json(source: str | Path | dict, what: str) -> dict:
    """A dict as given, or the JSON object in the file ``source``; unreadable: a ReconstructionError."""
    if isinstance(source, dict):
        return source
    try:
        return json.loads(Path(source).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ReconstructionError(f"cannot read {what} {source}: {exc}") from exc
