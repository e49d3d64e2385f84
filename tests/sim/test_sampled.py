"""The z-domain analysis of the sampled 1-DOF loop (console.sim.sampled) against the loop's own state matrix
and against the simulator it linearizes."""

import numpy as np
import pytest

from console.sim import sampled
from console.sim.onedof import OneDofPlant
from console.sim.sweep import ContactTask, simulate_cells
from console.teleop.controllers import CONTROLLERS

MODELLED = [n for n, c in CONTROLLERS.items() if c.linear_model is not None]


def _direct(master, slave, d_fwd: int, d_bwd: int) -> int:
    a = sampled.closed_loop_matrix(master, slave, d_fwd, d_bwd)
    return int(np.sum(np.abs(np.linalg.eigvals(a)) > sampled._RADIUS))


@pytest.mark.parametrize("name", MODELLED)
def test_the_winding_count_equals_the_closed_loop_matrix_eigenvalues(name):
    """Every modelled law, soft and stiff tissue, delays across and beyond the laws' margins."""
    for k in (300.0, 3000.0, 2e4):
        master, slave = sampled.side_models(name, None, k)
        delays = (0, 1, 3, 8, 20, 45)
        roots = sampled.unstable_roots(master, slave, [2 * d + 1 for d in delays])
        assert list(roots) == [_direct(master, slave, d, d) for d in delays], (name, k)


def test_only_the_round_trip_matters():
    master, slave = sampled.side_models("kff", None, 500.0)
    for d_fwd, d_bwd in ((0, 9), (9, 0), (3, 6), (4, 5)):
        n = d_fwd + d_bwd + 1
        assert sampled.unstable_roots(master, slave, [n])[0] == _direct(master, slave, d_fwd, d_bwd)
    # KFF on 500 N/m: the last stable round trip is 15 samples (7 ms each way) and the next one is not.
    assert list(sampled.stable("kff", None, 500.0, [15, 17])) == [1, 0]


@pytest.mark.parametrize(("name", "k", "delays", "tol_per_s"), [
    ("kff", 500.0, (3, 5, 7), 0.01),
    ("kff_rsc", 2000.0, (8, 12, 13), 0.01),
    # P+d: two slow modes close together beat in a 12 s run, so the fit is coarser.
    ("peff", 500.0, (36, 37, 38), 0.07),
])  # fmt: skip
def test_the_slowest_mode_decays_as_fast_as_in_the_simulation(name, k, delays, tol_per_s):
    """The closed-loop matrix's spectral radius, as a rate ``ln(rho) / T``, is the decay the simulator's run
    shows (its fitted growth rate) on stable cells near the boundary, where the slowest mode dominates."""
    master, slave = sampled.side_models(name, None, k)
    d = np.array(delays)
    cells = simulate_cells(name, None, d, np.full(d.shape, k), ContactTask(duration_s=12.0))
    for i, di in enumerate(delays):
        rho = np.max(np.abs(np.linalg.eigvals(sampled.closed_loop_matrix(master, slave, di, di))))
        rate = np.log(rho) / 1e-3
        assert rate < 0 and bool(cells["stable"][i])
        assert cells["growth"][i] == pytest.approx(rate, rel=0.03, abs=tol_per_s), (name, di)


def test_the_wave_controllers_drift_is_neutral_not_unstable():
    """Wave variables carry no position: the loop has a root at z = 1 (a constant offset) at every delay. It
    is counted stable, and nothing grows."""
    master, slave = sampled.side_models("wave", None, 1000.0)
    a = sampled.closed_loop_matrix(master, slave, 10, 10)
    assert np.max(np.abs(np.linalg.eigvals(a))) == pytest.approx(1.0, abs=1e-9)
    assert list(sampled.stable("wave", None, 1000.0, [1, 21, 201, 401])) == [1, 1, 1, 1]


def test_a_law_without_a_linear_model_has_no_answer():
    assert list(sampled.stable("kff+tdpa", None, 1000.0, [1, 3])) == [-1, -1]


def test_the_linearization_uses_the_plant_it_is_given():
    """More damping on the master's handle holds KFF on stiff tissue at delays the default plant loses, and
    the count still equals the plant's closed-loop matrix."""
    plant = OneDofPlant(b_master_n_s_per_m=30.0)
    round_trips = [1, 3, 5, 7, 9]
    assert sampled.stable("kff", None, 2000.0, round_trips).tolist() == [1, 0, 0, 0, 0]
    assert sampled.stable("kff", None, 2000.0, round_trips, plant=plant).tolist() == [1, 1, 1, 1, 1]
    master, slave = sampled.side_models("kff", None, 2000.0, plant)
    assert _direct(master, slave, 4, 4) == 0


def test_no_tissue_is_refused_with_a_reason():
    with pytest.raises(ValueError, match="stiffness must be > 0"):
        sampled.side_models("kff", None, 0.0)
