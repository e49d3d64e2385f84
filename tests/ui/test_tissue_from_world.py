"""The scene draws the real World's tissue from its snapshot (extra fields such as stiffness are ignored)."""

from console.sim.world import World
from console.ui import tissue


def test_patch_builds_from_the_world_snapshot():
    snap = World().snapshot()
    key, build = tissue.current(snap)
    assert key == ("snapshot", 0)
    patch = build()
    assert patch is not None
