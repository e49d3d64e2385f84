"""The predictive display's phantom: the slave's model at the master's undelayed command, shown on demand."""

import numpy as np

from console.kinematics import slave as slave_kin
from console.sim import commands as cmd
from console.sim.world import World
from console.teleop.controllers import CONTROLLERS
from console.ui import ConsoleUI
from console.ui.phantom import PHANTOM_NOTE, commanded_tool
from console.ui.scene import FULCRUM, PHANTOM
from tests.ui.conftest import publish
from tests.ui.fakes import InlineLoop


def _delayed_moving_loop() -> InlineLoop:
    w = World()
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": 200, "backward": 200}, "predictive_display": True}))
    w.handle(cmd.SetMasterTarget(tuple(w.target_p + np.array([0.02, 0.01, -0.03])), (1.0, 0.0, 0.0, 0.0)))
    return InlineLoop(w)


def test_the_phantom_stands_at_the_forward_kinematics_of_the_undelayed_command_not_at_the_slave(server):
    loop = _delayed_moving_loop()
    ui = ConsoleUI(server, loop, controllers=CONTROLLERS)
    try:
        snap = publish(ui, loop, 150)  # the master has moved; the slave has not seen it yet (200 ms)
        phantom = ui.phantom
        assert phantom.frame.visible and not PHANTOM.startswith(FULCRUM)  # the operator's view sees it
        T_cmd = commanded_tool(snap)
        assert T_cmd is not None and np.allclose(T_cmd[:3, 3], snap["master"]["mapped"]["position_m"])
        assert phantom.T_fulcrum_tool is not None and np.allclose(phantom.T_fulcrum_tool, T_cmd)
        # Its bodies are the links of joints whose forward kinematics is the command.
        joints = slave_kin.inverse_kinematics(T_cmd, gripper_opening_m=snap["slave"]["gripper_opening_m"])
        assert np.allclose(slave_kin.forward_kinematics(joints), T_cmd, atol=1e-9)
        expected = slave_kin.link_poses(joints)
        for name, T in phantom.link_poses.items():
            assert np.allclose(T, expected[name], atol=1e-9), name
        # ... and not the slave the loop recorded, which is one forward delay behind.
        slave_tip = np.asarray(snap["slave"]["pose"]["position_m"])
        assert np.linalg.norm(phantom.T_fulcrum_tool[:3, 3] - slave_tip) > 3e-3
        drawn_slave = ui.scene._bodies["slave"]["gripper"].position
        assert np.linalg.norm(phantom.bodies["gripper"].position - drawn_slave) > 3e-3
        # In the supervisory mode the master commands nothing: no phantom (the markers show the plan).
        phantom.update({**snap, "config": {**snap["config"], "mode": "supervisory"}})
        assert not phantom.frame.visible
    finally:
        ui.stop()


def test_the_toggle_patches_predictive_display_and_the_panel_says_what_the_phantom_is(server, loop, ui):
    assert PHANTOM_NOTE in ui.supervisory.note.content
    assert not ui.phantom.frame.visible  # off by default
    ui.supervisory.predictive.value = True  # as a browser's click does
    assert loop.world.config.predictive_display
    assert any(isinstance(c, cmd.PatchConfig) and c.patch == {"predictive_display": True} for c in loop.sent)
    publish(ui, loop)
    assert ui.phantom.frame.visible
    ui.supervisory.predictive.value = False
    publish(ui, loop)
    assert not ui.phantom.frame.visible
