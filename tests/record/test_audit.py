"""The audit trail in the session recording: who took the lease, changed the config and moved the robot
reads back from the real file, as ``GET /api/events`` shows it."""

from __future__ import annotations

from console.auth.roles import Actor
from console.record import Recorder, read_recording
from console.sim import lease
from console.sim.commands import Note, PatchConfig, SetMasterTarget, Signed, TakeLease
from console.sim.world import World, WorldParams
from tests.record.sessions import fake_link_snapshot


def test_lease_changes_config_changes_and_moves_are_recorded_with_who_did_them(tmp_path):
    world = World(WorldParams(seed=0))
    path = tmp_path / "audit.mcap"
    recorder = Recorder(path=path, config=world.config.to_json(), snapshot=fake_link_snapshot,
                        flush_rows=100).start()  # fmt: skip
    otto = Actor("otto", "operator", "browser #3", 3)
    ina = Actor("ina", "instructor", "rest")
    home = [float(x) for x in world.master.position_m]
    script = {
        5: Signed(ina, Note("signed in from 10.0.0.7")),
        10: Signed(otto, TakeLease()),
        20: Signed(ina, PatchConfig({"controller": "kff"})),
        30: Signed(otto, SetMasterTarget((home[0], home[1], home[2] + 0.001), (1.0, 0.0, 0.0, 0.0))),
    }
    for k in range(100):
        if k in script:
            c = script[k]
            lease.handle(world, c.actor, c.command)
        world.step()
        if k % 10 == 9:
            recorder.sink(world.drain_samples())
    recorder.close()
    assert recorder.error is None, recorder.error

    got = [(e["kind"], e["values"].get("user"), e["message"]) for e in read_recording(path).events]
    trail = [g for g in got if g[0] in ("audit", "lease")]
    assert [(kind, user) for kind, user, _ in trail] == [
        ("audit", "ina"),
        ("lease", "otto"),
        ("audit", "ina"),
        ("audit", "otto"),
    ]
    assert "signed in from 10.0.0.7" in trail[0][2]
    assert "took the control lease" in trail[1][2]
    assert "PatchConfig controller" in trail[2][2]
    assert "moves the master" in trail[3][2]
