"""Live plots: master vs slave motion, felt vs applied force, passivity energy, the device link, the safe set.

Samples are buffered at :data:`SAMPLES_HZ`; the charts' ``.data`` is replaced only a few times a second
(:data:`PLOT_RATE_HZ`) with the last ``window_s`` seconds (chosen in the Plots tab, up to
:data:`MAX_WINDOW_S`) on a time axis that ends at now, at most :data:`MAX_POINTS` points a series, which
keeps the browser light.

Motion is compared the way teleoperation is judged: the master's motion mapped into the slave's frame (its
displacement times the motion scale, ``master.mapped``), the slave's setpoint and its tool tip, each as a
displacement (mm) from where it was when the session (or the last reset) started, along one axis of the
fulcrum frame, all on one axis: perfect tracking draws one line, and the communication delay shows as the
slave's lag behind the master. Forces share one axis from 0.
"""

from __future__ import annotations

import collections
import time

import numpy as np
import viser

from console.ui.safeset import phase_curves

#: The history windows offered (s); the first chart shows the default.
WINDOWS_S = (4.0, 8.0, 15.0, 30.0, 60.0)
WINDOW_S = 8.0
MAX_WINDOW_S = max(WINDOWS_S)
#: Chart data is replaced at this rate (Hz).
PLOT_RATE_HZ = 4.0
#: Samples kept per second (the publisher's frames are decimated to this).
SAMPLES_HZ = 25.0
#: A series sends at most this many points (a long window is decimated).
MAX_POINTS = 500
#: Axes of the fulcrum frame the motion plot can show; z runs along the tool into the body.
AXES = {"z (insertion)": 2, "x": 0, "y": 1}

_T = {"x": {"time": False, "range": (-WINDOW_S, 0.0)}}
# Buffer columns.
_T_S, _MASTER, _SETPOINT, _TOOL, _F_ENV, _F_FELT, _F_MAX, _ENERGY, _RTT50, _RTT99, _LOSS = range(11)


def _link_stats(link: dict) -> tuple[float, float, float]:
    """Round trip p50, p99 (ms) and loss (%) of the first linked device; NaN for simulated devices."""
    for role in ("slave", "master"):
        dev = link.get(role)
        if isinstance(dev, dict):
            loss = dev.get("loss")
            return (
                float(dev.get("rtt_ms_p50", np.nan) or np.nan),
                float(dev.get("rtt_ms_p99", np.nan) or np.nan),
                np.nan if loss is None else 100.0 * float(loss),
            )
    return (np.nan, np.nan, np.nan)


def _series(label: str, color: str, **kw) -> dict:
    return {"label": label, "stroke": color, "width": 1.5, **kw}


def _positions_m(snap: dict) -> np.ndarray:
    """``(3, 3)``: the mapped master, the slave's setpoint and its tool tip, in the fulcrum frame (m)."""
    return np.array([
        snap["master"]["mapped"]["position_m"],
        snap["slave"]["setpoint"]["position_m"],
        snap["slave"]["pose"]["position_m"],
    ], dtype=float)  # fmt: skip


class LivePlots:
    """Time plots (in ``tab``) and the safe-set phase plot (in ``phase_tab``)."""

    def __init__(self, server: viser.ViserServer, tab, phase_tab):
        n = int(MAX_WINDOW_S * SAMPLES_HZ) + 8  # a cap; draw() cuts by time
        self._buf: collections.deque = collections.deque(maxlen=n)
        self._last_sample = -np.inf
        self._last_plot = 0.0
        self._origin_m: np.ndarray | None = None  # positions at the session's start, (3, 3)
        self.window_s = WINDOW_S
        self.axis = 2
        empty = (np.zeros(2), np.zeros(2))
        start = (np.array([-WINDOW_S, 0.0]), *[np.zeros(2)] * 3)
        with tab:
            self.window = server.gui.add_dropdown(
                "History (s)", tuple(f"{w:g}" for w in WINDOWS_S), initial_value=f"{WINDOW_S:g}",
                hint="How many seconds the charts show",
            )  # fmt: skip
            self.axis_choice = server.gui.add_dropdown(
                "Motion axis", tuple(AXES), initial_value="z (insertion)",
                hint="The fulcrum-frame axis of the motion chart (z runs along the tool into the body)",
            )  # fmt: skip
            self.position = server.gui.add_uplot(
                start,
                (
                    {"label": "t (s)"},
                    _series("master x scale", "#4a6fa5"),
                    _series("slave setpoint", "#7fbf7f", dash=[4, 4]),
                    _series("slave tool tip", "#2e8b57"),
                ),
                title="Motion from the start (mm): master (scaled) vs slave",
                scales={**_T, "y": {"auto": True}},
                axes=({}, {"size": 56}),
                aspect=1.6,
            )
            self.readout = server.gui.add_markdown("")
            self.force = server.gui.add_uplot(
                start,
                (
                    {"label": "t (s)"},
                    _series("|F| on the tissue", "#dc1e1e"),
                    _series("|F| felt", "#f58c00"),
                    _series("F_max", "#999999", dash=[6, 4], width=1),
                ),
                title="Force (N): applied to the tissue vs felt at the master",
                scales={**_T, "y": {"range": (0.0, None)}},  # from 0, the top follows the data
                axes=({}, {"size": 56}),
                aspect=1.6,
            )
            self.energy = server.gui.add_uplot(
                (np.array([-WINDOW_S, 0.0]), np.zeros(2)),
                ({"label": "t (s)"}, _series("passivity energy (mJ)", "#6a3d9a")),
                title="Passivity observer energy (mJ; below 0: the loop gave out energy)",
                scales=_T,
                axes=({}, {"size": 64}),
                aspect=2.0,
            )
            # The device link's own round trip and loss (a hardware or emulated device), measured apart from
            # the simulated communication delay; in simulation there is no link, and the chart says so.
            self.link_note = server.gui.add_markdown(
                "**Device link:** none in simulation (in-process devices)."
            )
            self.link = server.gui.add_uplot(
                start,
                (
                    {"label": "t (s)"},
                    _series("round trip p50 (ms)", "#1f77b4"),
                    _series("round trip p99 (ms)", "#d62728"),
                    _series("loss (%)", "#7f7f7f", dash=[4, 4]),
                ),
                title="Device link: round trip (ms), loss (%)",
                scales=_T,
                aspect=2.0,
                visible=False,
            )
        with phase_tab:
            self.phase = server.gui.add_uplot(
                (*empty, np.zeros(2), np.zeros(2)),
                (
                    {"label": "F (N)"},
                    _series("v max", "#e0a000"),
                    _series("v min", "#e0a000"),
                    {
                        "label": "state",
                        "stroke": "#dc1e1e",
                        "width": 0,
                        "points": {"show": True, "size": 10, "fill": "#dc1e1e"},
                    },
                ),
                title="Safe set: velocity into tissue (m/s) vs contact force (N)",
                scales={"x": {"time": False}, "y": {"auto": False, "range": (-1.0, 1.0)}},
                aspect=1.3,
            )
        self._phase_key: tuple | None = None
        self._phase_curves: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._linked: bool | None = None

        @self.window.on_update
        def _(_event) -> None:
            self.set_window(float(self.window.value))

        @self.axis_choice.on_update
        def _(_event) -> None:
            self.axis = AXES[str(self.axis_choice.value)]
            self._last_plot = 0.0  # redraw at the next frame

    def set_window(self, window_s: float) -> None:
        """Show the last ``window_s`` seconds (one of :data:`WINDOWS_S`)."""
        if window_s not in WINDOWS_S:
            raise ValueError(f"window must be one of {WINDOWS_S} s, got {window_s!r}")
        self.window_s = float(window_s)
        x = {"time": False, "range": (-self.window_s, 0.0)}
        for chart in (self.position, self.force, self.energy, self.link):
            chart.scales = {**(chart.scales or {}), "x": x}
        self._last_plot = 0.0

    def push(self, snap: dict, now: float | None = None) -> bool:
        """Buffer one snapshot; replace the charts' data when due. Returns whether it did."""
        t = float(snap["time_s"])
        if t - self._last_sample >= 0.9 / SAMPLES_HZ or t < self._last_sample:
            if t < self._last_sample:
                self._buf.clear()  # the loop was reset: time starts over
                self._origin_m = None
            self._last_sample = t
            positions = _positions_m(snap)
            if self._origin_m is None:
                self._origin_m = positions
            safety = snap["safety"]
            self._buf.append(
                (
                    t,
                    *(1e3 * (positions - self._origin_m)[:, self.axis]),
                    float(np.linalg.norm(snap["forces"]["environment_n"])),
                    float(np.linalg.norm(snap["forces"]["feedback_n"])),
                    float(safety["f_max_n"]) if safety["enabled"] else np.nan,
                    1e3 * float(snap["passivity_energy_j"]),
                    *_link_stats(snap.get("link") or {}),
                )
            )
        now = time.monotonic() if now is None else now
        if now - self._last_plot < 1.0 / PLOT_RATE_HZ or len(self._buf) < 2:
            return False
        self._last_plot = now
        self.draw(snap)
        return True

    def draw(self, snap: dict) -> None:
        a = np.asarray(self._buf, dtype=float)
        a = a[a[:, _T_S] >= a[-1, _T_S] - self.window_s]
        a = a[:: max(1, -(-len(a) // MAX_POINTS))] if len(a) > MAX_POINTS else a
        x = a[:, _T_S] - a[-1, _T_S]
        self.position.data = (x, a[:, _MASTER], a[:, _SETPOINT], a[:, _TOOL])
        self.force.data = (x, a[:, _F_ENV], a[:, _F_FELT], a[:, _F_MAX])
        self.energy.data = (x, a[:, _ENERGY])
        linked = bool(np.isfinite(a[:, _RTT50]).any())
        if linked != self._linked:
            self._linked = linked
            self.link.visible, self.link_note.visible = linked, not linked
        if linked:
            self.link.data = (x, a[:, _RTT50], a[:, _RTT99], a[:, _LOSS])
        self.readout.content = _readout(a[-1], snap)
        self._draw_phase(snap["safety"])

    def _draw_phase(self, safety: dict) -> None:
        key = (safety["f_min_n"], safety["f_max_n"], repr(safety.get("params")))
        if key != self._phase_key:
            self._phase_key = key
            self._phase_curves = phase_curves(safety)
            f, lo, hi = self._phase_curves
            v = np.abs(np.concatenate([lo, hi]))
            v = v[np.isfinite(v)]
            v_span = 1.25 * (float(v.max()) if v.size and v.max() > 0 else 1.0)
            self.phase.scales = {
                "x": {"time": False, "auto": False, "range": (0.0, 1.15 * float(safety["f_max_n"]))},
                "y": {"auto": False, "range": (-v_span, v_span)},
            }
        f, lo, hi = self._phase_curves
        f0 = float(safety["normal_force_n"])
        v0 = float(safety["normal_velocity_m_s"])
        # uPlot's aligned mode shares one sorted x axis: slot the state point into the force grid.
        i = int(np.searchsorted(f, f0))
        x = np.insert(f, i, f0)
        state = np.full(x.shape, np.nan)
        state[i] = v0
        self.phase.data = (
            x,
            np.insert(hi, i, np.interp(f0, f, hi)),
            np.insert(lo, i, np.interp(f0, f, lo)),
            state,
        )


def _readout(row: np.ndarray, snap: dict) -> str:
    """The latest values under the motion chart: what the charts' lines are now, and the delay that shows
    as the slave's lag."""
    delay = snap.get("delay_ms") or {}
    return (
        f"now: master x scale **{row[_MASTER]:+.1f} mm**, slave **{row[_TOOL]:+.1f} mm** "
        f"(error {row[_MASTER] - row[_TOOL]:+.1f} mm) · |F| tissue {row[_F_ENV]:.2f} N, "
        f"felt {row[_F_FELT]:.2f} N · delay {delay.get('forward', 0):g} ms → / "
        f"{delay.get('backward', 0):g} ms ←"
    )
