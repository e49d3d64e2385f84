"""One frozen settings object for a console process: ports, rates, limits. Units in the names.

Timing constants that the loop and the publisher share are module constants with a comment each.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The loop's fixed step: 1 kHz is the accepted haptic rate (the dVRK and Raven II teleoperate at 1 kHz).
LOOP_DT_S = 1e-3
#: When the loop falls this far behind its schedule it stops trying to catch up and re-syncs to the clock
#: (MuJoCo viewer style): simulated time then lags wall time by the missed ticks, counted as overruns.
MAX_SYNC_LAG_S = 0.02
#: The loop publishes a snapshot every this many ticks (100 Hz): enough for a 30-60 Hz scene and for REST.
SNAPSHOT_EVERY_TICKS = 10
#: The scene publishes at this rate, never at the loop rate (one atomic frame each).
SCENE_RATE_HZ = 50.0
#: The force the slave can apply at the tool tip (N): the force bound's actuator limit ``tau_m``, so also the
#: largest force bound ``f_max_n`` a config may ask for (holding ``F_max`` statically takes ``F_max``).
SLAVE_FORCE_LIMIT_N = 20.0
#: Master handle targets farther than this from the master's base are out of its reach (m).
MASTER_REACH_M = 0.35
#: No fresh master command for this long: the slave holds (dVRK and Raven II use a 30 ms watchdog).
WATCHDOG_S = 0.030


@dataclass(frozen=True)
class Settings:
    """Process-wide settings of ``python -m console serve`` (fixed for the life of the process)."""

    host: str = "127.0.0.1"
    viewer_port: int = 8080
    api_port: int = 8000
    loop_dt_s: float = LOOP_DT_S
    snapshot_every_ticks: int = SNAPSHOT_EVERY_TICKS
    scene_rate_hz: float = SCENE_RATE_HZ
    token: str | None = None
    recordings_dir: str = "recordings"
    #: Where maps run through the REST API keep their stores and pictures (console.api.maps).
    maps_dir: str = "maps"
    record: bool = True
    slave_link: str = "sim"
    master_link: str = "sim"
    #: Browser origins besides the viewer's own that may open its websocket (``http(s)://HOST[:PORT]``):
    #: the name the console is reached by through a proxy or from another machine (console.ui.origin).
    allowed_origins: tuple[str, ...] = ()
    #: The users file (console.auth.users): who may sign in, with which role; None: the token alone.
    users_file: str | None = None
    #: Browsers that have not signed in may watch as observers (instead of seeing only the sign-in form).
    open_viewing: bool = False
    #: The REST API as browsers reach it (a proxy's address), for the sign-in form; None: this host's.
    public_api_url: str | None = None


#: The mapped master this far outside the tissue ends the safety layer's contact phase (its F_min hold):
#: the operator lifts the tool off on purpose (console.sim.world, the panel's F_min hint).
RELEASE_MARGIN_M = 0.002
#: Samples between a master position and the force it comes back as, beyond the channels' delays: the slave
#: acts on it in the same tick, its tissue force is measured after its step, and the master reads that
#: message one tick later (the 6-DOF world and the 1-DOF sweeps alike; Colgate's bound with latency).
LOOP_LATENCY_SAMPLES = 2
