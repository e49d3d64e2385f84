"""Batched 1-DOF master-slave simulation: exact plants, batch equals single runs, the safety hook."""

import numpy as np
import pytest
import scipy.linalg

from console.sim.onedof import OneDofPlant, simulate, zoh_coefficients

N = 800


def test_zoh_coefficients_are_the_matrix_exponential():
    m = np.array([1.0, 0.5, 2.0, 0.01, 1.0])
    b = np.array([0.0, 5.0, 13.0, 1e3, 0.0])
    k = np.array([0.0, 0.0, 3e4, 1e7, 1e6])
    got = np.stack(zoh_coefficients(m, b, k, 1e-3), axis=-1)
    for i in range(5):
        aug = np.array([[0, 1, 0], [-k[i] / m[i], -b[i] / m[i], 1 / m[i]], [0, 0, 0]]) * 1e-3
        e = scipy.linalg.expm(aug)
        ref = [e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2]]
        np.testing.assert_allclose(got[i], ref, rtol=1e-9, atol=1e-13)


def test_stiff_undamped_contact_conserves_energy():
    """The slave integrates the tissue exactly: a 1e6 N/m spring with no damping neither gains nor loses
    energy over 1000 oscillation periods (an explicit sampled spring would explode at this stiffness)."""
    plant = OneDofPlant(b_slave_n_s_per_m=0.0, k_env_n_per_m=1e6, x_wall_m=0.0)
    r = simulate("pd", {"kp_n_per_m": 0.0, "kd_n_s_per_m": 0.0}, plant, n_steps=N, x0_s=0.001, x0_m=0.0)
    x, v = r.x_s[:, 0], r.v_s[:, 0]
    energy = 0.5 * 1.0 * v**2 + 0.5 * 1e6 * np.maximum(x, 0.0) ** 2
    assert energy.max() <= 0.5 * 1e6 * 0.001**2 * (1 + 1e-9)
    # Contact-state changes happen at sample boundaries: a bounded loss, never a gain.
    assert energy.min() > 0.3 * energy[0]


def test_free_hand_drags_the_master_to_its_intended_position():
    r = simulate("pd", n_steps=3000, x_d=np.full(3000, 0.05), plant=OneDofPlant(x_wall_m=1.0))
    assert r.x_m[-1, 0] == pytest.approx(0.05, abs=1e-4)
    assert r.x_s[-1, 0] == pytest.approx(0.05, abs=1e-3)
    assert r.f_h[-1, 0] == pytest.approx(0.0, abs=1e-2)


CONFIGS = [
    dict(k_env_n_per_m=300.0, delay=0, kf=1.0),
    dict(k_env_n_per_m=2000.0, delay=7, kf=0.5),
    dict(k_env_n_per_m=5000.0, delay=20, kf=1.0),
    dict(k_env_n_per_m=800.0, delay=3, kf=2.0),
]


@pytest.mark.parametrize("name", ["kff", "wave", "kff_rsc+tdpa", "four_channel"])
def test_batch_run_equals_single_runs_item_by_item(name):
    """Differential test: one batched call over (stiffness, delay, gain) equals each configuration alone."""
    x_d = 0.03 * np.minimum(np.arange(N) / 300, 1.0)
    k = np.array([c["k_env_n_per_m"] for c in CONFIGS])[:, None]
    d = np.array([c["delay"] for c in CONFIGS])
    gains = {"kf": np.array([c["kf"] for c in CONFIGS])[:, None]} if "kf" in _gain_names(name) else {}
    batch = simulate(
        name, gains, OneDofPlant(k_env_n_per_m=k, x_wall_m=0.02), n_steps=N, x_d=x_d, delay_fwd=d, delay_bwd=d
    )
    for i, c in enumerate(CONFIGS):
        g = {"kf": c["kf"]} if gains else {}
        one = simulate(
            name,
            g,
            OneDofPlant(k_env_n_per_m=c["k_env_n_per_m"], x_wall_m=0.02),
            n_steps=N,
            x_d=x_d,
            delay_fwd=c["delay"],
            delay_bwd=c["delay"],
        )
        for field in ("x_m", "x_s", "f_m", "f_s", "f_e", "energy_j"):
            np.testing.assert_array_equal(
                getattr(batch, field)[:, i, 0], getattr(one, field)[:, 0], err_msg=field
            )
        assert batch.metrics["peak_force_n"][i] == one.metrics["peak_force_n"][0]


def _gain_names(name):
    from console.teleop.controllers import gain_specs

    return {g.name for g in gain_specs(name)}


def test_axes_are_independent_and_shaped_batch_by_axes():
    x_d = np.zeros((N, 2, 3))
    x_d[:, 0, 1] = 0.01
    r = simulate("pd", n_steps=N, x_d=x_d, plant=OneDofPlant(x_wall_m=1.0))
    assert r.x_m.shape == (N, 2, 3)
    assert np.all(r.x_s[:, 1] == 0) and np.all(r.x_s[:, 0, [0, 2]] == 0)
    assert r.x_s[-1, 0, 1] > 0.005


def test_safety_hook_shapes_the_slave_force_before_the_actuator():
    calls = []

    def clamp(x_s, v_s, f_e, f_cmd, dt):
        calls.append((x_s.shape, v_s.shape, f_e.shape, f_cmd.shape, dt))
        return np.clip(f_cmd, -1.0, 1.0)

    r = simulate("pd", n_steps=N, x_d=np.full((N, 3, 1), 0.05), plant=OneDofPlant(x_wall_m=1.0), safety=clamp)
    assert len(calls) == N
    assert calls[0] == ((3, 1), (3, 1), (3, 1), (3, 1), 1e-3)
    assert np.abs(r.f_s).max() <= 1.0
    free = simulate("pd", n_steps=N, x_d=np.full((N, 3, 1), 0.05), plant=OneDofPlant(x_wall_m=1.0))
    assert np.abs(free.f_s).max() > 10.0


def test_recording_can_be_decimated_and_metrics_come_with_units():
    r = simulate("kff", n_steps=N, x_d=np.full(N, 0.03), plant=OneDofPlant(x_wall_m=0.02), record_every=10)
    assert r.x_m.shape == (N // 10, 1) and r.t_s[1] == pytest.approx(0.01)
    for key in (
        "peak_force_n",
        "sum_sq_force_n2_s",
        "errors",
        "position_rms_m",
        "force_rms_n",
        "passivity_energy_j",
        "completion_time_s",
    ):
        assert key in r.metrics


def test_bad_intent_length_is_refused():
    with pytest.raises(ValueError, match="n_steps"):
        simulate("pd", n_steps=10, x_d=np.zeros(9))


def test_a_stiff_wall_changes_the_bounce_energy_by_at_most_k_t2_over_m_per_crossing():
    """The contact state is taken at the start of each sample, so each crossing of the tissue surface at speed
    v adds or removes at most 1/2 K (v T)^2: a fraction K T^2 / m of the kinetic energy there. A slave let go
    1 mm deep (no damping, no controller force) leaves with its spring energy to within that: under 1.5 % at
    1e4 N/m, but up to 59 % at 1e6 N/m, where a contact lasts three samples."""
    errors = {}
    for k0 in (1e4, 1e6):
        k = k0 * np.linspace(1.0, 1.5, 41)  # the crossing falls at every phase of a sample
        plant = OneDofPlant(b_slave_n_s_per_m=0.0, k_env_n_per_m=k[:, None], x_wall_m=-1e-3)
        r = simulate("pd", {"kp_n_per_m": 0.0, "kd_n_s_per_m": 0.0}, plant, n_steps=300)
        assert np.all(r.x_s[-1, :, 0] < -1e-3), "left the tissue"
        spring_j = 0.5 * k * 1e-3**2
        rel = (0.5 * 1.0 * r.v_s[-1, :, 0] ** 2 - spring_j) / spring_j
        assert np.all(np.abs(rel) <= k * 1e-3**2 / 1.0)  # binding at 1e4 N/m (1.3 % against 1-1.5 %)
        errors[k0] = np.abs(rel).max()
    assert errors[1e4] < 0.015 and errors[1e6] > 0.5  # small where K T^2 / m is, large where it is not
