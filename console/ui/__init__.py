"""The browser console: viser scene and GUI panels that render the loop's snapshots and send it commands.

``ConsoleUI(server, loop).start()`` is the whole surface; the modules behind it each do one job.
"""

from console.ui.console_ui import ConsoleUI

__all__ = ["ConsoleUI"]
