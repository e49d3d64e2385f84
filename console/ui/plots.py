"""Live plots: master vs slave position, contact vs displayed force, passivity energy, and the safe set.

Samples are buffered at the publisher's rate; the charts' ``.data`` is replaced only a few times a second
(:data:`PLOT_RATE_HZ`) with the last :data:`WINDOW_S` seconds on a time axis that ends at now, which keeps
the browser light. Positions are compared as heights in the scene's world frame (both machines' frames
are placed by :mod:`console.ui.layout`), on two axes so that the motion scale does not hide the lag.
"""

from __future__ import annotations

import collections
import time

import numpy as np
import viser

from console.ui import layout
from console.ui.safeset import phase_curves

#: Charts scroll over this many seconds.
WINDOW_S = 8.0
#: Chart data is replaced at this rate (Hz).
PLOT_RATE_HZ = 4.0
#: Samples kept per second (the publisher's frames are decimated to this).
SAMPLES_HZ = 25.0

_T = {"x": {"time": False, "range": (-WINDOW_S, 0.0)}}


def _height_mm(T_world_frame: np.ndarray, p) -> float:
    return 1e3 * float(T_world_frame[2, :3] @ np.asarray(p, dtype=float) + T_world_frame[2, 3])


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


class LivePlots:
    """Time plots (in ``tab``) and the safe-set phase plot (in ``phase_tab``)."""

    def __init__(self, server: viser.ViserServer, tab, phase_tab):
        n = int(2 * WINDOW_S * SAMPLES_HZ)  # a cap; draw() cuts by time
        self._buf: collections.deque = collections.deque(maxlen=n)
        self._last_sample = -np.inf
        self._last_plot = 0.0
        empty = (np.zeros(2), np.zeros(2))
        with tab:
            self.position = server.gui.add_uplot(
                (np.array([-WINDOW_S, 0.0]), *[np.zeros(2)] * 3),
                (
                    {"label": "t (s)"},
                    _series("master handle", "#4a6fa5", scale="master"),
                    _series("slave setpoint", "#7fbf7f", scale="slave", dash=[4, 4]),
                    _series("slave tool tip", "#2e8b57", scale="slave"),
                ),
                title="Height: master (left, mm) vs slave (right, mm)",
                scales={**_T, "master": {"auto": True}, "slave": {"auto": True}},
                axes=({}, {"scale": "master"}, {"scale": "slave", "side": 1, "grid": {"show": False}}),
                aspect=1.6,
            )
            self.force = server.gui.add_uplot(
                (np.array([-WINDOW_S, 0.0]), *[np.zeros(2)] * 3),
                (
                    {"label": "t (s)"},
                    _series("|F| on the tissue", "#dc1e1e"),
                    _series("|F| felt", "#f58c00"),
                    _series("F_max", "#999999", dash=[6, 4], width=1),
                ),
                title="Force (N)",
                scales=_T,
                aspect=1.6,
            )
            self.energy = server.gui.add_uplot(
                (np.array([-WINDOW_S, 0.0]), np.zeros(2)),
                ({"label": "t (s)"}, _series("passivity energy", "#6a3d9a")),
                title="Passivity observer energy (J)",
                scales=_T,
                aspect=2.0,
            )
            # The device link's own round trip and loss (a hardware or emulated device; empty in simulation),
            # measured apart from the simulated communication delay.
            self.link = server.gui.add_uplot(
                (np.array([-WINDOW_S, 0.0]), *[np.zeros(2)] * 3),
                (
                    {"label": "t (s)"},
                    _series("round trip p50 (ms)", "#1f77b4"),
                    _series("round trip p99 (ms)", "#d62728"),
                    _series("loss (%)", "#7f7f7f", dash=[4, 4]),
                ),
                title="Device link (linked devices only; none in simulation): round trip (ms), loss (%)",
                scales=_T,
                aspect=2.0,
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

    def push(self, snap: dict, now: float | None = None) -> bool:
        """Buffer one snapshot; replace the charts' data when due. Returns whether it did."""
        t = float(snap["time_s"])
        if t - self._last_sample >= 0.9 / SAMPLES_HZ or t < self._last_sample:
            if t < self._last_sample:
                self._buf.clear()  # the loop was reset: time starts over
            self._last_sample = t
            safety = snap["safety"]
            self._buf.append(
                (
                    t,
                    _height_mm(layout.T_WORLD_MASTER_BASE, snap["master"]["pose"]["position_m"]),
                    _height_mm(layout.T_WORLD_FULCRUM, snap["slave"]["setpoint"]["position_m"]),
                    _height_mm(layout.T_WORLD_FULCRUM, snap["slave"]["pose"]["position_m"]),
                    float(np.linalg.norm(snap["forces"]["environment_n"])),
                    float(np.linalg.norm(snap["forces"]["feedback_n"])),
                    float(safety["f_max_n"]) if safety["enabled"] else np.nan,
                    float(snap["passivity_energy_j"]),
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
        a = a[a[:, 0] >= a[-1, 0] - WINDOW_S]
        x = a[:, 0] - a[-1, 0]
        self.position.data = (x, a[:, 1], a[:, 2], a[:, 3])
        self.force.data = (x, a[:, 4], a[:, 5], a[:, 6])
        self.energy.data = (x, a[:, 7])
        self.link.data = (x, a[:, 8], a[:, 9], a[:, 10])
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
