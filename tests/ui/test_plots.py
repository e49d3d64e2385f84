"""Live plots, readouts and the safe-set phase plot."""

import numpy as np
import pytest

from console.ui import plots, safeset
from console.ui.status import status_markdown
from tests.ui.conftest import publish


def run_seconds(ui, loop, seconds: float, frame_ticks: int = 20) -> dict:
    snap = None
    for _ in range(int(seconds * 1000 / frame_ticks)):
        snap = loop.run(frame_ticks)
        ui.plots.push(snap, now=snap["time_s"])  # plot clock = sim clock: every redraw is due on time
    return snap


def test_plots_scroll_over_the_window(ui, loop):
    run_seconds(ui, loop, plots.WINDOW_S + 4)
    ui.plots.draw(loop.snapshot())
    x = ui.plots.position.data[0]
    assert x[-1] == 0.0 and x[0] >= -plots.WINDOW_S - 0.1
    assert x[0] <= -plots.WINDOW_S + 0.2
    for chart in (ui.plots.position, ui.plots.force, ui.plots.energy):
        assert len({len(a) for a in chart.data}) == 1
        assert np.all(np.diff(chart.data[0]) > 0)


def test_plot_data_goes_out_a_few_times_a_second(ui, loop):
    snap = loop.run(10)
    sent = [ui.plots.push(snap, now=t) for t in np.arange(0, 1, 1 / 50)]
    assert sum(sent) <= plots.PLOT_RATE_HZ + 1


def test_phase_plot_holds_the_state_point_on_a_sorted_force_axis(ui, loop):
    publish(ui, loop)
    ui.plots.draw(loop.snapshot())
    x, _, _, state = ui.plots.phase.data
    assert np.all(np.diff(x) >= 0)
    assert np.sum(np.isfinite(state)) == 1


def test_safe_set_curves_bound_a_band_from_the_safety_layer():
    pytest.importorskip("console.safety.boundary")
    f, lo, hi = safeset.phase_curves({"f_min_n": 0.5, "f_max_n": 5.0})
    assert f[0] == 0.0 and f[-1] == pytest.approx(5.0)
    contact = np.isfinite(lo)
    assert np.all(hi[contact] >= lo[contact] - 1e-12)
    assert hi[0] > 0  # a free tool may approach the tissue, below the approach speed
    assert hi[-1] == pytest.approx(0.0, abs=1e-9)  # at F_max no further push is safe


def test_status_shows_the_state_rates_and_delays(loop):
    snap = loop.run(5)
    snap["loop"] = {"rate_hz": 999.7, "step_p99_ms": 1.07, "compute_p99_ms": 0.2, "overruns": 0, "ticks": 5}
    text = status_markdown(snap)
    for piece in ("FOLLOWING", "999.7 Hz", "1.07 ms", "0 ms →", "passivity"):
        assert piece in text


def test_link_round_trip_and_loss_are_plotted_for_a_linked_device():
    link = {"status": "ok", "kind": "udp", "slave": {"rtt_ms_p50": 0.15, "rtt_ms_p99": 0.4, "loss": 0.01}}
    assert plots._link_stats(link) == (0.15, 0.4, 1.0)
    sim = plots._link_stats({"status": "ok", "kind": "sim"})
    assert all(v != v for v in sim)  # NaN: nothing to plot for in-process devices


def test_status_says_when_the_loop_faulted(loop):
    snap = loop.run(5)
    snap["loop"] = {"rate_hz": 1000.0, "step_p99_ms": 1.0, "compute_p99_ms": 0.2, "overruns": 0, "ticks": 5}
    assert "FAULT" not in status_markdown(snap)
    snap.update(mode="estop", fault={"time_s": 1.0, "error": "ValueError: boom"})
    text = status_markdown(snap)
    assert "E-STOP" in text and "FAULT" in text and "ValueError: boom" in text and "Reset" in text


def test_status_raises_a_banner_when_the_loop_is_degraded(loop):
    snap = loop.run(5)
    snap["loop"] = {"rate_hz": 612.0, "step_p99_ms": 2.0, "compute_p99_ms": 1.5, "overruns": 40, "ticks": 5,
                    "real_time_factor": 0.612, "degraded": True}  # fmt: skip
    text = status_markdown(snap)
    assert "LOOP DEGRADED" in text and "612 Hz" in text and "0.61x" in text
    snap["loop"]["degraded"] = False
    assert "DEGRADED" not in status_markdown(snap)


def _crossing_s(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` passes ``level`` (linear between samples)."""
    i = int(np.flatnonzero(np.sign(y - level) != np.sign(y[0] - level))[0])
    return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))


@pytest.mark.parametrize("delay_ms", [0, 200])
def test_the_motion_chart_shows_master_and_slave_on_one_axis_with_the_delay_as_lag(server, delay_ms):
    """The real loop: a 10 mm move of the handle along the tool, in free space. On the chart the master's
    trace (times the motion scale) and the slave's both move by 10 mm x scale, and the slave's lags the
    master's by the forward delay."""
    from console.sim import commands as cmd
    from console.sim.world import World

    w = World()
    w.handle(cmd.PatchConfig({"delay_ms": {"forward": delay_ms, "backward": delay_ms}}))
    chart = plots.LivePlots(server, server.gui.add_folder("plots"), server.gui.add_folder("phase"))
    chart.set_window(8.0)
    scale = float(w.snapshot()["config"]["scale"])
    steps = round(1.0 / plots.SAMPLES_HZ / w.params.dt_s)
    move_at = 1.0
    for i in range(int(4.0 / w.params.dt_s)):
        if i == int(move_at / w.params.dt_s):
            # Up the master's z: the mapping turns it into the slave's withdrawal along the tool (-z).
            up = tuple(w.target_p + np.array([0.0, 0.0, 0.010]))
            w.handle(cmd.SetMasterTarget(up, (1.0, 0.0, 0.0, 0.0)))
        w.step()
        if i % steps == 0:
            snap = w.snapshot()
            chart.push(snap, now=snap["time_s"])
    chart.draw(w.snapshot())
    t, master, setpoint, tool = (np.asarray(a) for a in chart.position.data)
    moved = 10.0 * scale
    for trace in (master, tool):
        assert abs(trace[-1] - trace[0]) == pytest.approx(moved, rel=0.1)
    half = master[0] + (master[-1] - master[0]) / 2
    lag_ms = 1e3 * (_crossing_s(t, tool, half) - _crossing_s(t, master, half))
    assert lag_ms == pytest.approx(delay_ms, abs=20.0)
    setpoint_lag_ms = 1e3 * (_crossing_s(t, setpoint, half) - _crossing_s(t, master, half))
    assert setpoint_lag_ms == pytest.approx(delay_ms, abs=20.0)
    assert f"delay {delay_ms} ms" in chart.readout.content
