"""The simulated workstation as the loop owns it: master, channel, controllers, safety, slave, tissue.

One tick (``dt_s``, 1 ms) in order:

1. **Master side.** Forward kinematics of the master; the handle position is mapped into the slave's fulcrum
   frame (registration ``R_fulcrum_master``, motion scale, clutch offsets); the master half of the selected
   controller turns it and the last message from the slave into the feedback force ``F_m``, which the master's
   motors render (power-consistently scaled: ``F_handle = -scale R^T F_m``). The operator's hand pulls the
   handle toward the intended pose. The message to the slave also carries the mapped tool orientation and the
   gripper command.
2. **Forward channel** (delay, jitter, loss).
3. **Slave side.** The slave half of the controller gives ``F_s`` from the delayed master message and the
   slave's own measurements; the force-bounding layer (report chapter 6) bounds it along the tissue normal,
   locally and without delay; the slave's interaction port (``M_s x'' + B_s x' = F_s + F_tissue``, the
   Cartesian model the chapter-5 analysis uses) moves the commanded tool tip; the closed-form inverse
   kinematics, the safety monitor (limits, watchdog, e-stop) and the joint servos, lead screws and
   hydraulics (chapter 4) move the robot, whose measured pose comes from the parallel-stage forward
   kinematics. The tissue force (eq. 6.4) acts at the commanded tip, which the servos track.
4. **Backward channel**, and the passivity observer's energy update.

References: Cavusoglu 1997, chapters 3-6; shared/design/TELEOPERATION.md for the controller equations.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from console.config import LOOP_DT_S, RELEASE_MARGIN_M, SLAVE_FORCE_LIMIT_N
from console.devices import DeviceFactory, sim_devices
from console.kinematics.se3 import quat_wxyz
from console.plant import tissue as tissue_mod
from console.plant._integrate import mass_damper_zoh_floats
from console.safety import hybrid as hybrid_mod
from console.safety import monitor as monitor_mod
from console.safety.events import Event, EventLog
from console.safety.hybrid import SafetyParams, SafetyState
from console.safety.multidof import filter_cartesian_floats
from console.sim import camera_arm, camera_control, world_commands
from console.sim import lease as lease_mod
from console.sim.camera_arm import CameraArm, camera_json, holder
from console.sim.liveconfig import LiveConfig, default_config
from console.sim.orientation import R_FULCRUM_MASTER, R_VIEW_MASTER, shaft_rotation, tool_rotation
from console.sim.oscillation import OscillationWatch
from console.sim.palpation_rig import PalpationRig
from console.sim.samples import SampleBuffer
from console.sim.supervisory import Supervisory
from console.sim.world_snapshot import record_row
from console.teleop import channel as chan
from console.teleop import mapping as teleop_mapping
from console.teleop import switching
from console.teleop.controllers import get_controller, validate_gains
from console.teleop.mapping import _affine_rows
from console.teleop.messages import MSG_LEN, Local, initial_message

#: Tool tip at rest, in the fulcrum frame: 10 cm into the body, tool pointing straight in.
P_FULCRUM_TIP_HOME = np.array([0.0, 0.0, 0.10])
#: Shared read-only zeros for the unmeasured slots of the local records (a write would raise, not leak).
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
_R_MASTER_FULCRUM = np.ascontiguousarray(R_FULCRUM_MASTER.T)
_EYE4 = np.eye(4)
#: After a pause the handle counts as caught up with its target within this distance and speed (m, m/s),
#: or after RESYNC_MAX_S at the latest.
RESYNC_M = 0.5e-3
RESYNC_SPEED_M_S = 5e-3
RESYNC_MAX_S = 1.0
#: Ticks between updates of the camera arm's target (clutch, follow) and of a scope-frame registration.
CAMERA_EVERY_TICKS = 10
#: Camera updates the follow mode's tip history spans: the largest video latency, and one more.
VIDEO_UPDATES = 52


@dataclass(frozen=True)
class WorldParams:
    #: The tick; a loop process paces the world at this step (LoopClient hands it the console's).
    dt_s: float = LOOP_DT_S
    #: The slave's interaction port: the tool tip's apparent mass and damping (Cartesian, per axis).
    slave_mass_kg: float = 0.5
    slave_damping_n_s_per_m: float = 5.0
    #: Force the slave can apply at the tip (the force-bounding layer's tau_m).
    slave_force_limit_n: float = SLAVE_FORCE_LIMIT_N
    #: Stiffness range the force-bounding layer is robust to (the tissue's true stiffness is unknown to it).
    safety_k_min_n_per_m: float = 100.0
    safety_k_max_n_per_m: float = 1e4
    #: Gripper opening for a fully open master gripper (m); table 2.3 asks for 8 mm.
    gripper_max_m: float = 0.008
    seed: int = 0
    #: Devices: "sim" (in-process models) or a link URL (``udp://host:port``, ``itp://host:port``); a world
    #: with a link URL takes its devices from the composition root (:func:`console.worlds.console_world`).
    slave_link: str = "sim"
    master_link: str = "sim"


def default_surface() -> tissue_mod.BumpPatch:
    """An organ-like bump whose top is 12 mm below the resting tool tip, outward normal toward the fulcrum."""
    return tissue_mod.BumpPatch(
        origin_m=np.array([0.0, 0.0, 0.12]), R_fulcrum_patch=np.diag([1.0, -1.0, -1.0]),
        height_m=0.008, width_m=0.03,
    )  # fmt: skip


class World:
    """Owns all mutable state of the simulated workstation; see the module docstring for one tick."""

    def __init__(
        self,
        params: WorldParams | None = None,
        config: LiveConfig | None = None,
        *,
        devices: DeviceFactory | None = None,
        **kwargs,
    ):
        self.params = params or WorldParams(**kwargs)
        if devices is None:
            if (self.params.master_link, self.params.slave_link) != ("sim", "sim"):
                raise ValueError("a world with linked devices is built by console.worlds.console_world")
            devices = sim_devices
        self._devices = devices
        self.config = config or default_config()
        self.surface = default_surface()
        self._tissue_cache = None
        self._safety_cache = None
        self._map_cache = None
        self._affine: tuple | None = None
        self.tissue_revision = 0
        self.tissue_name = "default"
        self.events = EventLog(256)
        self.estop_requested = False
        self.paused_at_s: float | None = None  # monotonic clock when running was set false
        #: Simulated time until which the mapping stays frozen after a pause (the handle catching up with a
        #: target moved meanwhile); inf while paused (set on the first tick after Start); None: not resyncing.
        self.resync_until_s: float | None = None
        self.reset_requested = False
        self.rng = np.random.default_rng(self.params.seed)
        self._link_was_lost = False
        self.samples = SampleBuffer()
        #: Live-config changes and events since the last drain (recordings keep them beside the rows).
        self.changes: list[dict] = []
        self._events_drained = 0
        #: Set when a tick raised (see :meth:`fault`): the world holds until a reset, every face reports it.
        self.fault_info: dict | None = None
        self._last_snapshot: dict | None = None
        #: The control lease (console.sim.lease): who may move the robot; None when nobody holds it.
        self.lease = None
        #: When each actor last sent a master target (one audit event per stream of them).
        self.audit_streams: dict = {}
        #: The palpation scene (console.sim.palpation_rig), or None: the tissue is then one spring.
        self.palpation: PalpationRig | None = None
        self.home()

    # construction -------------------------------------------------------------------------------------
    def home(self) -> None:
        p = self.params
        self.t_s = 0.0
        self.tick = 0
        self.master = self._make_device("master")
        self.target_p = self.master.position_m.copy()
        self.target_R = self.master.rotation.copy()
        #: ``(target_R, its wxyz)``: the record's quaternion, converted again only when target_R is replaced.
        self.target_quat: tuple | None = None
        self.gripper_cmd = 0.5
        T_home = np.eye(4)
        T_home[:3, 3] = P_FULCRUM_TIP_HOME
        self.slave = self._make_device("slave", T_home)
        self.x_s = P_FULCRUM_TIP_HOME.copy()
        self.v_s = np.zeros(3)
        #: Plans and shared control (console.sim.supervisory): the plans' records outlive a reset.
        sup = getattr(self, "supervisory", None)
        if sup is None:
            self.supervisory = Supervisory(p.dt_s, self.x_s)
        else:
            sup.home(self.x_s)
        self.R_s = np.eye(3)
        self.clutched = False
        self.holding = False
        #: The scope holder beside the instrument (console.sim.camera_arm); it moves no instrument joint.
        self.camera = CameraArm()
        #: The camera pedal (clutch mode): while held the master drives the scope and the instrument holds.
        self.camera_pedal = False
        self.camera_anchor: camera_control.ClutchAnchor | None = None
        self.follow_recentring = False
        #: The tool tip at each camera update, newest last: follow mode tracks the tip as the scope's video
        #: shows it, ``video_latency_ms`` old (image-based tracking, as robotic scope holders do).
        self.tip_video: deque[np.ndarray] = deque(maxlen=VIDEO_UPDATES)
        #: The camera joints and lens angle the mapping was registered with (scope frame), or None (lab).
        self._registered_for: tuple | None = None
        self._engage()
        self.f_tissue = np.zeros(3)
        self.contact = self._contact_now()
        self.f_m = np.zeros(3)
        #: The feedback force the master's motors render, in the master base frame (N).
        self.f_handle = np.zeros(3)
        self.f_s = np.zeros(3)
        self.f_applied = np.zeros(3)
        self.energy_j = 0.0
        self.oscillation = OscillationWatch()
        self.safety_state = SafetyState.initial(())
        #: The operator has lifted off (the mapped master beyond RELEASE_MARGIN_M): the contact phase stays
        #: released while it stays out, though the tool may still graze the surface on its way back up.
        self.leaving = False
        self.safety_active = False
        self.monitor_limits = self._monitor_limits()
        self.monitor_state = monitor_mod.MonitorState.initial(self.monitor_limits)
        self.mode = "following"
        self.workspace_limit: str | None = None
        self._build_channels()
        if self.palpation is not None:
            self.palpation.restart(self)
        self._start_controller()
        self._last_sent_s = -1.0
        self._last_arrival_s = 0.0
        # The first packet arrives after the forward delay: that wait is not a lost link.
        self.grace_until_s = self.config.delay_ms.forward * 1e-3 + 2 * p.dt_s
        # The force bound's compiled law compiled (or loaded from the cache) now, not at the first contact;
        # the tool orientation's, not in the first tick. The tool orientation's comes last: its entry in the
        # cache is what console._jit.cache_is_warm looks for.
        hybrid_mod.step_floats(self._safety_params(), False, 0.0, 0.0, 0.0, p.dt_s)
        tool_rotation(self.x_s, (1.0, 0.0, 0.0, 0.0))

    def _make_device(self, role: str, T_home=None):
        """The device of ``role`` from the world's device factory (:mod:`console.devices`): the in-process
        models or a device behind a link, the same interface either way (:class:`console.devices.
        MasterDevice`, :class:`console.devices.SlaveDevice`); linked devices add ``link_health()``."""
        p = self.params
        old = getattr(self, role, None)
        if old is not None and hasattr(old, "close"):
            old.close()
        if T_home is None:
            T_home = np.eye(4)
            T_home[:3, 3] = P_FULCRUM_TIP_HOME
        return self._devices(role, p.dt_s, T_home, 0.5 * p.gripper_max_m)

    def link_health(self) -> dict:
        """Health of the device links: ``status`` "lost" if either linked device is lost."""
        out = {"status": "ok", "kind": "sim"}
        for role in ("master", "slave"):
            dev = getattr(self, role)
            health = getattr(dev, "link_health", None)
            if health is not None:
                h = health()
                out[role] = h
                out["kind"] = h.get("kind", "udp")
                if h.get("status") != "ok":
                    out["status"] = "lost"
        return out

    def close(self) -> None:
        """Release linked devices (sockets); the in-process models need nothing."""
        for role in ("master", "slave"):
            dev = getattr(self, role, None)
            if dev is not None and hasattr(dev, "close"):
                dev.close()

    def _monitor_limits(self) -> monitor_mod.MonitorLimits:
        lo, hi = self.slave.geometry.limits.actuator_bounds()
        # Table 2.3: wrist flexion 360 deg/s, roll 540 deg/s; 0.5 m/s is the lead-screw stage's top speed.
        vmax = [0.5, 0.5, 0.5, math.radians(540), math.radians(360), math.radians(540)]
        return monitor_mod.MonitorLimits(
            lo, hi, np.array(vmax), force_max_n=3.0 * self.params.slave_force_limit_n
        )

    def _tissue_params(self) -> tissue_mod.TissueParams:
        k = self.config.tissue.stiffness_n_per_m
        if self._tissue_cache is None or self._tissue_cache.stiffness_n_per_m != k:
            self._tissue_cache = tissue_mod.TissueParams(stiffness_n_per_m=k)
        return self._tissue_cache

    def _safety_params(self) -> SafetyParams:
        """The force bound's parameters, rebuilt (and validated) only when the config's bounds change."""
        key = self.config.safety
        if self._safety_cache is None or (self._safety_cache[0] is not key and self._safety_cache[0] != key):
            self._safety_cache = (key, self.build_safety_params())
        return self._safety_cache[1]

    def build_safety_params(self, config: LiveConfig | None = None) -> SafetyParams:
        s = (config or self.config).safety
        p = self.params
        return SafetyParams(
            m_kg=p.slave_mass_kg, tau_max_n=p.slave_force_limit_n, k_min_n_per_m=p.safety_k_min_n_per_m,
            k_max_n_per_m=p.safety_k_max_n_per_m, f_min_n=s.f_min_n, f_max_n=s.f_max_n, substeps=1,
        )  # fmt: skip

    def _build_channels(self) -> None:
        c = self.config
        m_local, s_local = self._master_local(), self._slave_local()
        init_f = np.concatenate([initial_message(m_local), self._orientation_row()[None]], axis=0)
        init_b = np.concatenate([initial_message(s_local), np.zeros((1, MSG_LEN))], axis=0)
        dt = self.params.dt_s
        # The largest delay plus jitter the config may ask for later, in this world's samples.
        jitter = round(chan.MAX_JITTER_MS * 1e-3 / dt)
        capacity = int(chan.delay_samples_from_ms(chan.MAX_DELAY_MS, dt)) + jitter
        kw = {"capacity_samples": capacity, "rng": self.rng, "max_skip": 1}
        self.ch_fwd = chan.make_channel(init_f, chan.delay_samples_from_ms(c.delay_ms.forward, dt), **kw)
        self.ch_bwd = chan.make_channel(init_b, chan.delay_samples_from_ms(c.delay_ms.backward, dt), **kw)
        self.apply_channel_noise()
        self.msg_from_slave = init_b
        self.msg_from_master = init_f
        self._packet = init_f.copy()
        self._back = np.zeros_like(init_b)

    def apply_channel_noise(self) -> None:
        jitter = round(self.config.jitter_ms * 1e-3 / self.params.dt_s)
        for ch in (self.ch_fwd, self.ch_bwd):
            ch.jitter_max = int(jitter)
            ch.loss_prob = float(self.config.loss)
        if self.palpation is not None:
            self.palpation.set_noise(self)

    def controller_name(self) -> str:
        return self.config.controller + ("+tdpa" if self.config.tdpa else "")

    def _gains(self) -> dict:
        """The live gains, completed with the defaults of layers the config does not list (TDPA's)."""
        return dict(validate_gains(self.controller_name(), self.config.gains))

    def _start_controller(self) -> None:
        ctrl = get_controller(self.controller_name())
        gains = self._gains()
        self.master_rt = switching.start(ctrl, gains, self._master_local(), self.msg_from_slave[:3], "master")
        self.slave_rt = switching.start(ctrl, gains, self._slave_local(), self.msg_from_master[:3], "slave")

    def switch_controller(self) -> None:
        ctrl = get_controller(self.controller_name())
        gains = self._gains()
        m, s = self._master_local(), self._slave_local()
        self.master_rt = switching.switch(self.master_rt, ctrl, gains, m, self.msg_from_slave[:3], "master")
        self.slave_rt = switching.switch(self.slave_rt, ctrl, gains, s, self.msg_from_master[:3], "slave")

    # mapping ------------------------------------------------------------------------------------------
    def _engage(self) -> None:
        """Anchor the mapping so that the mapped master pose equals the slave's: no jump.

        The mapping (registration, motion scale, clutch anchors) is :mod:`console.teleop.mapping`; the tool
        orientation it carries is relative to the tool shaft (:mod:`console.sim.orientation`). Forces go
        back power-consistently (force scale = motion scale).
        """
        self._map_cache = None
        self.mapping = self._new_mapping()
        R_rel = shaft_rotation(self.x_s).T @ self.R_s
        self.clutch = teleop_mapping.engage(self.master.position_m, self.master.rotation, self.x_s, R_rel)

    def mapped(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mapped master position, velocity (fulcrum frame, scaled) and tool orientation (shaft frame).

        :func:`console.teleop.mapping.slave_command` in its affine form, whose terms are kept until the
        mapping or the clutch anchors change; the result is cached until the master moves (it is read
        several times a tick).
        """
        if self._map_cache is None:
            m, c = self.mapping, self.clutch
            terms = self._affine
            if terms is None or terms[0] is not m or terms[1] is not c:
                aff = teleop_mapping.affine_command(m, c)
                terms = self._affine = (m, c, aff, teleop_mapping.affine_floats(aff))
            out = _affine_rows(terms[3], *self.master.mapping_floats())
            self._map_cache = (out[:3], out[3:6], out[6:].reshape(3, 3))
        return self._map_cache

    def reseat(self) -> None:
        """The slave's Cartesian setpoint on its measured pose, at rest, and the mapping anchored there."""
        T = self.slave.T_measured
        self.x_s, self.v_s, self.R_s = T[:3, 3].copy(), np.zeros(3), T[:3, :3].copy()
        self._engage()

    def freeze(self) -> None:
        """Hold the mapped command where it is (clutch, hold, e-stop): the master moves freely meanwhile."""
        self.clutch = teleop_mapping.press(
            self.mapping, self.clutch, self.master.position_m, self.master.rotation
        )
        self._map_cache = None

    def realign(self) -> None:
        """Re-engage without a jump, unless something still holds: the command continues where it froze."""
        if self.clutched or self.holding or self.camera_pedal:  # an e-stop or a lost link: holding
            return
        self.clutch = teleop_mapping.release(
            self.mapping, self.clutch, self.master.position_m, self.master.rotation
        )
        self._map_cache = None

    def _resync(self) -> None:
        """After a pause the mapping stays frozen while the handle catches up with where the operator put
        the target meanwhile, then re-anchors there: the slave does not jump on Start."""
        if self.resync_until_s == math.inf:  # the first tick after Start: the catching up may take this long
            self.resync_until_s = self.t_s + RESYNC_MAX_S
        settled = np.linalg.norm(self.target_p - self.master.position_m) < RESYNC_M and np.linalg.norm(
            self.master.velocity_m_per_s()) < RESYNC_SPEED_M_S  # fmt: skip
        if settled or self.t_s >= self.resync_until_s or self.clutched or self.holding:
            self.resync_until_s = None
            self.realign()

    def rescale(self) -> None:
        """A new motion scale or registration: freeze with the old mapping, re-anchor with the new one (no
        jump)."""
        self.freeze()
        self.mapping = self._new_mapping()
        self._map_cache = None
        self.realign()

    def _new_mapping(self) -> teleop_mapping.Mapping:
        """The mapping of the config's motion scale and frame: the lab's fixed registration, or the scope's
        view as the camera arm holds it now (``R_fulcrum_master = R_fulcrum_cam R_VIEW_MASTER``)."""
        s = self.config.scale
        c = self.config.camera
        if c.mapping_frame == "scope":
            T, _ = self.camera.pose(c)
            R = teleop_mapping.registration(T[:3, :3], R_VIEW_MASTER)
            self._registered_for = (tuple(self.camera.joints), c.lens_angle_deg)
        else:
            R = R_FULCRUM_MASTER
            self._registered_for = None
        return teleop_mapping.Mapping(R, motion_scale=s, force_scale=s)

    def _master_local(self) -> Local:
        x, v, _ = self.mapped()
        return Local(x, v, _ZERO3, _ZERO3)

    def _slave_local(self) -> Local:
        # No copies: the tick replaces x_s, v_s and f_tissue with new arrays, it never writes into them.
        return Local(self.x_s, self.v_s, _ZERO3, -self.f_tissue)

    def _orientation_row(self, R: np.ndarray | None = None) -> np.ndarray:
        if R is None:
            _, _, R = self.mapped()
        row = np.zeros(MSG_LEN)
        row[:4] = quat_wxyz(R)
        row[4] = self.gripper_cmd
        row[5] = self.t_s  # send time: the slave's watchdog checks its freshness
        return row

    # the tick -----------------------------------------------------------------------------------------
    def step(self) -> None:
        if not self.config.running:
            return
        if self.fault_info is not None:
            self._hold_faulted()
            return
        p = self.params
        dt = p.dt_s
        # 1. Master side.
        x_m, v_m, R_m = self.mapped()
        f_m, out_m, self.master_rt = switching.master_step(
            self.master_rt, Local(x_m, v_m, _ZERO3, _ZERO3), self.msg_from_slave[:3], dt
        )
        control = self.config.mode  # direct, shared or supervisory (console.sim.supervisory)
        passive = self.clutched or self.holding or self.camera_pedal or self.mode == "estop"
        passive = passive or control == "supervisory"  # the slave runs a plan: the hand is not coupled
        self.f_m = np.zeros(3) if passive else f_m
        self.f_handle = f_handle = _to_handle(self.f_m, self.config.scale)
        # The packet: the controller's three axes, then orientation, gripper and send time. The channel
        # copies it into its buffer, so one array serves every tick.
        packet = self._packet
        packet[:3] = out_m
        packet[3, :6] = (*quat_wxyz(R_m), self.gripper_cmd, self.t_s)
        self.master.step(self.target_p, self.target_R, f_handle, 0.0, dt)
        self._map_cache = None
        if self.resync_until_s is not None:
            self._resync()
        if control != "direct":
            self.supervisory.master_tick(self)
        # 2. Forward channel.
        self.msg_from_master = chan.step(self.ch_fwd, packet)
        # 3. Slave side.
        x_s_prev = self.x_s
        f_s, out_s, self.slave_rt = switching.slave_step(
            self.slave_rt, self._slave_local(), self.msg_from_master[:3], dt
        )
        row = self.msg_from_master[3].tolist()
        fresh_time = self._command_time(row[5])
        mode_hold = self.mode in ("holding", "link_lost", "estop")
        if control == "supervisory":
            f_s = self.supervisory.slave_force(self, mode_hold)
        if mode_hold or not all(map(math.isfinite, f_s.tolist())):
            f_s = -p.slave_damping_n_s_per_m * self.v_s * 4.0  # brake to a stop
        self.f_s = f_s
        g = row[4]
        gripper = (0.0 if g < 0.0 else 1.0 if g > 1.0 else g) * p.gripper_max_m
        self.f_applied, self.safety_active = self._bound_force(f_s)
        lim = p.slave_force_limit_n
        f_total = [
            (-lim if f < -lim else lim if f > lim else f) + ft  # np.clip: NaN passes
            for f, ft in zip(self.f_applied.tolist(), self.f_tissue.tolist(), strict=True)
        ]
        x_new, v_new = mass_damper_zoh_floats(
            self.x_s.tolist(), self.v_s.tolist(), f_total, p.slave_mass_kg, p.slave_damping_n_s_per_m, dt
        )
        x_new, v_new = np.array(x_new), np.array(v_new)
        R_cmd = self.R_s if mode_hold else tool_rotation(x_new, row[:4])
        self._move_slave(x_new, v_new, R_cmd, gripper, fresh_time)
        self._touch()
        self._drive_camera()
        # 4. Backward channel and the passivity observer (energy delivered over the sample).
        back = self._back
        back[:3] = out_s
        if control != "direct":
            self.supervisory.report(self, back, row[5])
        self.msg_from_slave = chan.step(self.ch_bwd, back)
        if self.palpation is not None:
            self.palpation.after_tick(self)  # the tactile loop: taxel frames back with the same delay
        x_m_new, _, _ = self.mapped()
        self.energy_j += _dot(f_m, x_m_new - x_m) - _dot(self.f_s, self.x_s - x_s_prev)
        self.t_s += dt
        self.tick += 1
        if self.lease is not None and self.tick % 1000 == 0:
            lease_mod.expire(self)  # a lease nobody renews ends, and the robot holds
        record_row(self, self.samples.row())

    def _drive_camera(self) -> None:
        """The camera arm's tick: its target from the pedal or follow mode and the scope-frame registration
        (every :data:`CAMERA_EVERY_TICKS`), then a step toward the target. The e-stop holds the arm; while
        the instrument holds (e-stop reset, lost link) nothing drives it but an explicit target."""
        cam = self.camera
        if self.mode == "estop":
            if cam.moving:
                cam.halt()
            return
        if self.tick % CAMERA_EVERY_TICKS == 0:
            c = self.config.camera
            driving = self.mode not in ("holding", "link_lost")
            if self.camera_pedal and self.camera_anchor is not None and driving:
                m = self.master
                q = camera_control.clutch_target(
                    holder(c), self.camera_anchor, m.position_m, m.rotation, self.config.scale
                )
                cam.set_target(camera_arm.clear_of_tissue(q, self.surface))
            elif c.mode == "follow" and driving:
                q, self.follow_recentring = camera_control.follow_target(
                    holder(c), cam.scope_joints(), self._tip_in_video(c.video_latency_ms),
                    math.radians(c.follow_dead_zone_deg), self.follow_recentring,
                )  # fmt: skip
                if q is not None:
                    cam.set_target(camera_arm.clear_of_tissue(q, self.surface))
            registered = self._registered_for
            if registered is not None and registered != (tuple(cam.joints), c.lens_angle_deg):
                self.rescale()  # the camera moved: the mapping follows it, the instrument holds still
        if cam.moving:
            cam.step(self.params.dt_s)

    def _tip_in_video(self, latency_ms: float) -> np.ndarray:
        """The tool tip as the scope's video shows it now: ``latency_ms`` old, at the camera's update rate."""
        self.tip_video.append(self.slave.T_measured[:3, 3].copy())
        back = round(latency_ms * 1e-3 / (CAMERA_EVERY_TICKS * self.params.dt_s))
        return self.tip_video[max(len(self.tip_video) - 1 - back, 0)]

    def press_camera_pedal(self) -> None:
        """The camera pedal down (clutch mode): the instrument holds, the handle drives the scope."""
        if self.camera_pedal:
            return
        self.freeze()
        self.camera_pedal = True
        T, _ = self.camera.pose(self.config.camera)
        self.camera_anchor = camera_control.ClutchAnchor(
            self.master.position_m.copy(), self.master.rotation.copy(), self.camera.scope_joints(), T.copy()
        )

    def release_camera_pedal(self) -> None:
        """The camera pedal up: the scope stands where it is, the instrument re-engages without a jump (in
        the scope's new view when the mapping is in the scope frame)."""
        if not self.camera_pedal:
            return
        self.camera_pedal = False
        self.camera_anchor = None
        self.camera.halt()
        self.rescale()

    def drain_samples(self) -> dict | None:
        """Rows since the last drain, with the config changes and events that happened meanwhile."""
        rows = self.samples.drain()
        if rows is None:
            return None
        new_events = self.events.total - self._events_drained
        events = [e.to_json() for e in self.events.latest(min(new_events, len(self.events.events)))]
        self._events_drained = self.events.total
        changes, self.changes = self.changes, []
        chunk = {"rows": rows, "events": events, "config_changes": changes}
        tactile = None if self.palpation is None else self.palpation.log.drain()
        if tactile is not None:
            chunk["tactile"] = tactile
        return chunk

    def _command_time(self, sent_s: float) -> float:
        """When the freshest master command arrived, for the watchdog.

        A new packet arrived this tick when its send time advanced. A delay increase of D samples holds the
        stream for D samples by design (nothing is lost), so the watchdog is told it is fresh meanwhile.
        """
        if sent_s > self._last_sent_s or self.t_s < self.grace_until_s:
            self._last_sent_s = max(sent_s, self._last_sent_s)
            self._last_arrival_s = self.t_s
        return self._last_arrival_s

    def _bound_force(self, f_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
        if not self.config.safety.enabled:
            return f_cmd, False
        # The law works along the inward normal of the nearest tissue point.
        nx, ny, nz = self.contact.normal.tolist()
        if (
            not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz))
            or nx * nx + ny * ny + nz * nz < 0.25
        ):
            return f_cmd, False
        inward = (-nx, -ny, -nz)
        f, self.safety_state, intervened = filter_cartesian_floats(
            self._safety_params(),
            self.safety_state,
            self.v_s,
            inward,
            self.f_tissue,
            f_cmd,
            self.params.dt_s,
            release=self._operator_leaves(),
        )
        if intervened and not self.safety_active:
            self._log_force_bound(f_cmd, inward, f)
        return np.array(f), intervened

    def _log_force_bound(self, f_cmd: np.ndarray, inward: tuple, f: tuple) -> None:
        """The event of the force bound taking over (logged when it starts to)."""
        ft = self.f_tissue.tolist()
        f_n = max(-(ft[0] * inward[0] + ft[1] * inward[1] + ft[2] * inward[2]), 0.0)
        f_cmd_n = float(f_cmd @ np.array(inward))
        f_applied_n = f[0] * inward[0] + f[1] * inward[1] + f[2] * inward[2]
        v_n = float(self.v_s @ np.array(inward))
        self.log(Event(self.t_s, "force_bound", "force bound overrides the command",
                        {"f_cmd_n": f_cmd_n, "f_applied_n": f_applied_n, "v_normal_m_s": v_n,
                         "f_normal_n": f_n}))  # fmt: skip

    def _touch(self) -> None:
        """The tissue's contact with the tool tip where it is now."""
        self.contact = self._contact_now()
        self.f_tissue = self.contact.force_n

    def _contact_now(self) -> tissue_mod.Contact:
        """Eq. (6.4) at the tip; in a palpation scene, the integral of the pressure over the tool's face."""
        if self.palpation is not None:
            return self.palpation.touch(self.x_s, self.config.tissue.stiffness_n_per_m)
        return tissue_mod.contact(self.surface, self._tissue_params(), self.x_s, self.v_s)

    def _operator_leaves(self) -> bool:
        """The operator lifts the tool off on purpose: the contact phase (``F_min`` held) ends.

        Once in contact the law keeps the force above ``F_min`` so the tool does not bounce off; a surgeon
        retracting on purpose must not be pushed back, so the phase ends when the mapped master position is
        more than ``RELEASE_MARGIN_M`` outside the tissue, or the master is clutched.
        """
        if self.clutched:
            return True
        if self.config.mode == "supervisory":  # the plan keeps contact while it presses, not the master
            return self.supervisory.leaves()
        if not bool(self.safety_state.in_contact) and not self.leaving:
            return False  # nothing to release: spare the surface query (a mesh query is not free)
        x_m = self.msg_from_master[:3, 0]  # the delayed master position the slave knows
        gap = tissue_mod.gap_m(self.surface, x_m)
        # Held while the master stays out: released for one tick only, the law would take the grazing tool
        # back into contact the next and hold it pressed in, the force flipping each tick.
        self.leaving = math.isfinite(gap) and gap > RELEASE_MARGIN_M
        return self.leaving

    def _move_slave(self, x_new, v_new, R_cmd, gripper_m, command_time_s) -> None:
        """The slave toward the command: inverse kinematics, the safety monitor, the servos."""
        T = _EYE4.copy()  # a new pose each tick: the slave keeps it as its setpoint
        T[:3, :3] = R_cmd
        T[:3, 3] = x_new
        limit = self.slave.solve(T, gripper_m)
        if limit is not None:
            # Unreachable: the tip stays where it was; the monitor logs the refused command.
            if self.workspace_limit != limit:
                msg = f"tool tip held at the workspace limit ({limit})"
                self.log(Event(self.t_s, "workspace_limit", msg, {"limit": limit, "tip_position_m": x_new}))
            self.workspace_limit = limit
            v_new = np.zeros(3)
            x_new = self.x_s
            R_cmd = self.R_s
        else:
            self.workspace_limit = None
        self.x_s, self.v_s, self.R_s = x_new, v_new, R_cmd
        s = self.slave
        out, self.monitor_state = monitor_mod.monitor_step_floats(
            self.monitor_limits, self.monitor_state, self.t_s, self.params.dt_s,
            command_time_s, s.actuators_setpoint, x_new,
            s.actuators_measured, s.actuator_velocity(), s.T_measured[:3, 3], self.f_tissue,
            estop_pressed=self.estop_requested, reset=self.reset_requested,
        )  # fmt: skip
        self.estop_requested = self.reset_requested = False
        for e in out.events:
            self.log(e)
        self._set_mode(out.mode)
        self.slave.apply(out.setpoint_jp)
        self.slave.step()

    def _set_mode(self, monitor_mode: str) -> None:
        if self._link_lost():
            monitor_mode = "link_lost" if monitor_mode != "estop" else monitor_mode
        if monitor_mode == "estop":
            mode = "estop"
        elif monitor_mode == "link_lost":
            mode = "link_lost"
        elif self.holding or monitor_mode == "holding":
            mode = "holding"
        elif self.clutched or self.camera_pedal:  # the camera pedal clutches the instrument too
            mode = "clutched"
        elif self.safety_active:
            mode = "safety_override"
        else:
            mode = "following"
        if mode in ("estop", "link_lost") and self.mode not in ("estop", "link_lost"):
            self.freeze()
            self.holding = True  # motion resumes only after an explicit Enable (or Reset)
        self.mode = mode

    def _link_lost(self) -> bool:
        lost = False
        for dev in (self.master, self.slave):
            health = getattr(dev, "link_health", None)
            if health is not None and health().get("status") != "ok":
                lost = True
        if lost and not self._link_was_lost:
            self.log(Event(self.t_s, "watchdog", "device link lost: holding", self.link_health(), "error"))
        elif not lost and self._link_was_lost:
            self.log(Event(self.t_s, "watchdog_cleared", "device link back: Enable to resume", {}, "info"))
        self._link_was_lost = lost
        return lost

    def log(self, event: Event) -> None:
        self.events = self.events.append(event)

    # commands -----------------------------------------------------------------------------------------
    def handle(self, command):
        """Apply one command (see :mod:`console.sim.world_commands`); returns a JSON-ready answer."""
        return world_commands.handle(self, command)

    def set_target(self, p: np.ndarray, R: np.ndarray | None = None, gripper: float | None = None) -> None:
        """Headless runs and replays: the operator's intended handle pose, no validation round trip."""
        self.target_p = p
        if R is not None:
            self.target_R = R
        if gripper is not None:
            self.gripper_cmd = float(gripper)

    def fault(self, exc: Exception, latch: bool = True) -> None:
        """A tick (``latch``) or a fire-and-forget command raised: log it; a tick's fault latches the
        e-stop and holds the world (:meth:`_hold_faulted`) until a reset clears it."""
        world_commands.fault(self, exc, latch)

    def stalled(self, gap_s: float, how: str = "stood still") -> None:
        """The loop stood still (or ``was paused``) for ``gap_s``, longer than the watchdog
        (console.sim.runner; a pause with linked devices): log it and hold, and keep linked devices holding
        too (their own watchdog has tripped: they are not re-enabled behind the operator's back), until an
        Enable."""
        latched = self.mode == "estop" or self.fault_info is not None
        then = "held after the reset until Enable" if latched else "holding, Enable to resume"
        msg = f"the loop {how} for {1e3 * gap_s:.0f} ms: {then}"
        self.log(Event(self.t_s, "loop_stall", msg, {"gap_s": gap_s}, "error"))
        if not latched:
            if not self.holding:
                self.freeze()
                self.holding = True
            self.mode = "holding"
        for dev in (self.master, self.slave):  # in an e-stop too: the device's own latched fault stays
            hold = getattr(dev, "hold", None)
            if hold is not None:
                hold()

    def _hold_faulted(self) -> None:
        """A tick after a fault: nothing is stepped that raised, the robot holds where it stopped (a
        simulated arm stands still; a linked device gets no commands, so its own watchdog holds it) and time
        goes on, so snapshots and the record show the fault instead of stopping."""
        self.mode = "estop"
        self.f_m = self.f_handle = np.zeros(3)
        self.t_s += self.params.dt_s
        self.tick += 1
        try:
            record_row(self, self.samples.row())
        except Exception:  # a world too broken to record: the fault event says why
            self.samples.discard_row()

    def measured_now(self) -> monitor_mod.Measured:
        s = self.slave
        q = np.array(s.actuators_measured)
        return monitor_mod.Measured(q, s.actuator_velocity(), s.T_measured[:3, 3], self.f_tissue)

    # reading ------------------------------------------------------------------------------------------
    def camera_json(self) -> dict:
        """The camera arm and its scope (``snapshot()["camera"]``, ``GET /api/camera``)."""
        return camera_json(self.camera, self.config.camera, self.slave.T_measured[:3, 3], self.camera_pedal)

    def snapshot(self) -> dict:
        """The latest state for every reader; a world whose state cannot be read faults, and readers then
        get the last good snapshot marked with the fault, never nothing."""
        from console.sim.world_snapshot import build_snapshot, faulted_snapshot

        try:
            self.oscillation.update(self.t_s, float(np.linalg.norm(self.f_tissue)))
            snap = build_snapshot(self)
        except Exception as exc:
            if self.fault_info is None:
                self.fault(exc)
            return faulted_snapshot(self, self._last_snapshot)
        self._last_snapshot = snap
        return snap


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a @ b`` of two 3-vectors in floats."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return a0 * b0 + a1 * b1 + a2 * b2


_R_MF_ROWS = _R_MASTER_FULCRUM.tolist()


def _to_handle(f_fulcrum_n: np.ndarray, scale: float) -> np.ndarray:
    """The force the master renders for a slave-side force: ``-scale R_fulcrum_master^T f`` (floats)."""
    fx, fy, fz = f_fulcrum_n.tolist()
    k = -scale
    return np.array([k * (r0 * fx + r1 * fy + r2 * fz) for r0, r1, r2 in _R_MF_ROWS])
