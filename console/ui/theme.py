"""Readable labels: viser draws its controls' labels in a light grey (about 3.3:1 on white), which reads as
"disabled". One style rule, sent once as part of the panel, darkens them to about 10:1 (WCAG AA asks for
4.5:1); the controls that are disabled keep their own dimmed look."""

from __future__ import annotations

import viser

#: The labels' colour: Mantine's dark grey 8.
LABEL_COLOR = "#343a40"

READABLE_CSS = f"<style>.mantine-Text-root > label {{ color: {LABEL_COLOR} !important; }}</style>"


def readable_labels(server: viser.ViserServer) -> None:
    """Add the style rule to the panel of every browser."""
    server.gui.add_html(READABLE_CSS)
