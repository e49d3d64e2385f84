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
