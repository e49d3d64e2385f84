"""Readouts: operating state, loop rate and step-time p99, delays, link, forces, passivity energy.

One markdown block at the top of the panel, rewritten a few times a second (:data:`STATUS_RATE_HZ`), and
only when its text changed.
"""

from __future__ import annotations

import time

import numpy as np
import viser

from console.ui import layout

#: Readouts are rewritten at this rate (Hz): faster is unreadable and costs a message each.
STATUS_RATE_HZ = 5.0

# Plain words: a headless or minimal browser may have no emoji font.
MODE_BADGE = {
    "following": "FOLLOWING",
    "clutched": "CLUTCHED",
    "safety_override": "SAFETY OVERRIDE",
    "link_lost": "LINK LOST",
    "estop": "E-STOP",
    "paused": "PAUSED",
    "holding": "HOLDING",
}


def _distance(d) -> str:
    # None or infinite: no tissue under the tool (free space).
    return f", {1e3 * d:.1f} mm to tissue" if d is not None and np.isfinite(d) else ""


def _not_guaranteed(safety: dict) -> str:
    if not safety.get("enabled") or safety.get("guaranteed", True):
        return ""
    lo, hi = safety.get("k_range_n_per_m", (None, None))
    if hi is None:
        return ", **not guaranteed**"
    return f", **not guaranteed** (tissue outside {lo:g}-{hi:g} N/m)"


def _rendering(rendering: dict | None) -> list[str]:
    """A row only when the master cannot render the tissue passively (Colgate's condition fails)."""
    if not rendering or rendering.get("passive") is not False:
        return []
    felt, k_max = rendering["felt_stiffness_n_per_m"], rendering["max_passive_stiffness_n_per_m"]
    d = rendering.get("latency_samples", 0)
    why = f"2 b / ((1 + 2 d) T), d = {d}"
    return [f"| rendering | **not passive**: {felt:.0f} N/m felt > {k_max:.0f} N/m ({why}) |"]


def status_markdown(snap: dict) -> str:
    loop = snap["loop"]
    delay = snap["delay_ms"]
    safety = snap["safety"]
    f_env = float(np.linalg.norm(snap["forces"]["environment_n"]))
    f_fb = float(np.linalg.norm(snap["forces"]["feedback_n"]))
    link = snap["link"]
    fault = snap.get("fault")
    degraded = bool(loop.get("degraded"))
    factor = loop.get("real_time_factor", 0.0)
    rate = loop["rate_hz"]
    banner = f"**LOOP DEGRADED: {rate:.0f} Hz, {factor:.2f}x real time: delays last longer than set**"
    osc = snap.get("oscillation") or {}
    hz, swing = osc.get("frequency_hz") or 0.0, osc.get("swing_n") or 0.0
    ringing = [f"**OSCILLATING at {hz:.1f} Hz, {swing:.1f} N swing: {osc.get('cause')}**", ""]
    ringing = ringing if osc.get("active") else []
    lines = [
        *([banner, ""] if degraded else []),
        *ringing,
        f"**{MODE_BADGE.get(snap['mode'], snap['mode'])}** · {snap['controller']} · "
        f"t = {snap['time_s']:.1f} s",
        "",
        *(
            [f"**FAULT: the loop stopped the robot ({fault['error']}). Reset to go on.**", ""]
            if fault
            else []
        ),
        "| | |",
        "|---|---|",
        f"| loop | {loop['rate_hz']:.1f} Hz, step p99 {loop['step_p99_ms']:.2f} ms |",
        f"| delay | {delay['forward']} ms → / ← {delay['backward']} ms |",
        f"| link | {link['status']} ({link['kind']}) |",
        f"| force | {f_env:.2f} N on tissue, {f_fb:.2f} N felt |",
        f"| safety | {'on' if safety['enabled'] else 'off'}{', **active**' if safety['active'] else ''}"
        f"{_not_guaranteed(safety)}{_distance(safety.get('distance_m'))} |",
        f"| passivity | {snap['passivity_energy_j']:.4f} J |",
        *_rendering(snap.get("rendering")),
    ]
    events = safety.get("events") or []
    if events:
        last = events[-1]
        lines += [
            "",
            f"*last event ({last.get('time_s', 0.0):.1f} s): {last.get('message', last.get('kind'))}*",
        ]
    return "\n".join(lines)


def legend_html() -> str:
    """What the scene's colours mean, and the arrows' scale."""

    def swatch(rgb) -> str:
        return f'<span style="color: rgb{tuple(rgb)}; font-size: 1.1em">■</span>'

    cm_per_n = 100 * layout.FORCE_ARROW_M_PER_N
    items = (
        (layout.COLOR_FORCE_ENV, "contact force"),
        (layout.COLOR_FORCE_FEEDBACK, "force felt at the handle"),
        (layout.COLOR_TARGET, "hand (gizmo) to handle"),
        (layout.COLOR_SHELL_IDLE, "safety margin (red: bound acting)"),
    )
    spans = " &nbsp;".join(f"{swatch(c)}&nbsp;{text}" for c, text in items)
    return (
        '<div style="font-size: 0.8em; line-height: 1.4; padding: 0 0.75em">'
        f"{spans} &nbsp;· arrows: 1 N = {cm_per_n:g} cm</div>"
    )


class StatusView:
    def __init__(self, server: viser.ViserServer):
        self.markdown = server.gui.add_markdown("*waiting for the loop…*")
        self.legend = server.gui.add_html(legend_html())
        self._last = 0.0
        self._mode: str | None = None

    def update(self, snap: dict, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        # A change of operating state shows at once; the numbers can wait for the next tick.
        if now - self._last < 1.0 / STATUS_RATE_HZ and snap["mode"] == self._mode:
            return
        self._last = now
        self._mode = snap["mode"]
        text = status_markdown(snap)
        if text != self.markdown.content:
            self.markdown.content = text
