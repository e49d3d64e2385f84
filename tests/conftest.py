"""Shared test setup.

The repository root goes on ``sys.path`` so that test-only world factories (``"tests.sim.worlds:..."``)
import in the loop's spawned child process too (spawn copies the parent's ``sys.path``).
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
