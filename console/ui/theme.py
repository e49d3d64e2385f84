"""Readable labels and a stale-values warning, as one piece of style sent at the top of the panel.

* viser draws its controls' labels in a light grey (about 3.3:1 on white), which reads as "disabled"; the
  rule darkens them to about 10:1 (WCAG AA asks for 4.5:1).
* When the connection drops, viser fades the panel and stops it taking input (an inline
  ``pointer-events: none`` on the panel's container) but leaves the last values showing, "FOLLOWING" and all.
  A banner at the top of the panel, hidden while connected, then says that those values are stale. It needs
  nothing from the server (which the browser no longer hears).
"""

from __future__ import annotations

import viser

#: The labels' colour: Mantine's dark grey 8.
LABEL_COLOR = "#343a40"
STALE_TEXT = "DISCONNECTED: the values below are stale (reconnecting…)"

PANEL_HTML = (
    "<style>"
    f".mantine-Text-root > label {{ color: {LABEL_COLOR} !important; }}"
    ".console-stale { display: none; }"
    'div[style*="pointer-events: none"] .console-stale { display: block; background: #c92a2a; color: #fff;'
    " font-weight: 700; padding: 0.45em 0.75em; margin: 0 0.5em 0.5em; border-radius: 4px; }"
    "</style>"
    f'<div class="console-stale">{STALE_TEXT}</div>'
)


def panel_style(server: viser.ViserServer) -> None:
    """Add the style and the (hidden) stale-values banner at the top of every browser's panel."""
    server.gui.add_html(PANEL_HTML)
