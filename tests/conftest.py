"""Shared test setup.

The repository root goes on ``sys.path`` so that test-only world factories (``"tests.sim.worlds:..."``)
import in the loop's spawned child process too (spawn copies the parent's ``sys.path``).
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# The loops the tests start claim their CPUs among themselves (console.sim.cpus), not against a console
# that may be running on the same machine, so what the tests see does not depend on one.
import os  # noqa: E402
import tempfile  # noqa: E402

os.environ.setdefault("CONSOLE_LOOP_LOCK_DIR", tempfile.mkdtemp(prefix="console-test-locks-"))

# The loop's compiled kernels (console._jit) are compiled, or loaded from their cache, here once (a world
# compiles them all when built): on a clean machine the first loop process a test starts would otherwise
# spend its start-up compiling them.
from console.sim.world import World  # noqa: E402

World().close()
