"""The controller family in the 1-DOF loop (report 5.2): tracking, force feedback, stability under delay."""

import numpy as np
import pytest

from console.sim.onedof import OneDofPlant, simulate
from console.teleop import twoport as tp
from console.teleop.controllers import CONTROLLERS, get_controller, validate_gains
from console.teleop.messages import F_SENSE, MSG_LEN, Local, V, X

N = 3000
PUSH = np.full(N, 0.03)  # the hand aims 1 cm beyond a tissue surface at 2 cm
SOFT = OneDofPlant(x_wall_m=0.02, k_env_n_per_m=500.0)


def oscillation(f: np.ndarray, start: int, stop: int) -> np.ndarray:
    return np.ptp(f[start:stop, ..., 0], axis=0)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_settles_on_soft_tissue_with_a_short_delay(name):
    """5 ms round trip, 500 N/m tissue: every law of the family comes to rest in contact."""
    r = simulate(name, n_steps=N, x_d=PUSH, plant=SOFT, delay_fwd=2, delay_bwd=2)
    assert oscillation(r.f_e, N - 500, N) < 0.05
    assert r.f_e[-1, 0] > 1.0, "in contact"
    assert np.all(np.isfinite(r.energy_j))


def test_ideal_coupling_tracks_and_is_transparent_at_zero_delay():
    """Lawrence's 4-channel at T = 0 (one sample of computation): the slave follows the master 10x closer
    than position control, and in contact the operator feels the environment force itself (F_h = F_e)."""
    t = np.arange(N) * 1e-3
    free = dict(n_steps=N, x_d=0.02 * np.sin(2 * np.pi * t), plant=OneDofPlant(x_wall_m=1.0))
    ideal, pd = simulate("four_channel", **free), simulate("pd", **free)
    err_4ch, err_pd = np.abs(ideal.x_m - ideal.x_s).max(), np.abs(pd.x_m - pd.x_s).max()
    assert err_4ch < 2e-4
    assert err_4ch < err_pd / 10
    r = simulate("four_channel", n_steps=N, x_d=PUSH, plant=OneDofPlant(x_wall_m=0.0, k_env_n_per_m=2000.0))
    assert r.f_h[-1, 0] == pytest.approx(r.f_e[-1, 0], rel=1e-4)
    assert r.x_m[-1, 0] == pytest.approx(r.x_s[-1, 0], abs=1e-6)
    assert np.abs(r.f_h - r.f_e)[1000:].max() < 0.05


def test_position_control_gives_no_force_and_kff_gives_the_contact_force():
    pd = simulate("pd", n_steps=N, x_d=PUSH, plant=SOFT)
    kff = simulate("kff", n_steps=N, x_d=PUSH, plant=SOFT, gains={"kf": 1.0})
    assert np.all(pd.f_m == 0)
    assert pd.x_m[-1, 0] == pytest.approx(0.03, abs=1e-4), "nothing stops the hand"
    assert kff.f_m[-1, 0] == pytest.approx(kff.f_e[-1, 0], rel=1e-3)
    assert kff.f_e[-1, 0] < pd.f_e[-1, 0], "the operator stops pushing when she feels the tissue"


def test_peff_master_force_is_kf_times_the_pd_error_against_the_delayed_slave():
    g = validate_gains("peff", {"kf": 0.5})
    msg = np.zeros((1, MSG_LEN))
    msg[..., X], msg[..., V] = 0.01, 0.1
    loc = Local(np.array([0.02]), np.array([0.3]), np.zeros(1), np.zeros(1))
    f_m, out, _ = get_controller("peff").master_step(g, (), loc, msg, 1e-3)
    expected = 0.5 * (g["kp_n_per_m"] * 0.01 + g["kd_n_s_per_m"] * 0.2)
    assert f_m[0] == pytest.approx(expected)
    assert out.shape == (1, MSG_LEN)


def test_kff_feeds_back_the_delayed_sensor_force():
    g = validate_gains("kff", {"kf": 2.0})
    msg = np.zeros((3, MSG_LEN))
    msg[:, F_SENSE] = [1.0, -2.0, 0.5]
    z = np.zeros(3)
    f_m, _, _ = get_controller("kff").master_step(g, (), Local(z, z, z, z), msg, 1e-3)
    np.testing.assert_allclose(f_m, [2.0, -4.0, 1.0])


def test_remote_site_compliance_lowers_the_contact_force():
    """RSC yields to the measured force, so the same hand push presses the tissue less than PD does."""
    stiff = OneDofPlant(x_wall_m=0.02, k_env_n_per_m=5000.0)
    f = {name: simulate(name, n_steps=N, x_d=PUSH, plant=stiff).f_e[-1, 0] for name in ("pd", "rsc")}
    assert f["rsc"] < 0.5 * f["pd"]


def test_kff_goes_unstable_as_delay_grows_and_the_onset_matches_the_two_port_margin():
    """500 N/m tissue: the two-port delay margin of KFF (eq. 5.9, Nyquist) is ~17 ms round trip. In the
    time domain (round trip = d_fwd + d_bwd + 1 samples) contact oscillations decay below it and persist
    above it (Lawn & Hannaford saw KFF trouble from 60 ms on stiffer set-ups)."""
    w = np.linspace(0.05, 400.0, 40000)
    z_op, z_env = tp.impedance(w, 0.5, 8.0, 300.0), tp.impedance(w, k_n_per_m=500.0)
    margin = tp.delay_margin_s(-tp.loop_gain(tp.h_params("kff", None, w), z_op, z_env), w)
    assert 0.014 < margin < 0.02
    one_way = np.array([2, 5, 12, 20])  # round trips 5, 11, 25, 41 ms
    r = simulate(
        "kff", n_steps=5000, x_d=np.full(5000, 0.03), plant=SOFT, delay_fwd=one_way, delay_bwd=one_way
    )
    early, late = oscillation(r.f_e, 2000, 3000), oscillation(r.f_e, 4000, 5000)
    stable = (2 * one_way + 1) * 1e-3 < margin
    assert np.all(late[stable] < 0.5 * early[stable] + 1e-3)
    assert np.all(late[~stable] > 0.8 * early[~stable])
    assert np.all(late[~stable] > 1.0)


def test_wave_controller_stays_stable_where_kff_does_not():
    """Stiff tissue (10 kN/m), round trips up to 0.4 s: KFF diverges, the wave controller's contact
    oscillation does not grow (passive channel)."""
    stiff = OneDofPlant(x_wall_m=0.02, k_env_n_per_m=1e4)
    one_way = np.array([0, 25, 100, 200])
    kw = dict(n_steps=6000, x_d=np.full(6000, 0.03), plant=stiff, delay_fwd=one_way, delay_bwd=one_way)
    wave, kff = simulate("wave", **kw), simulate("kff", **kw)
    assert np.all(oscillation(kff.f_e, 5000, 6000)[1:] > 100.0)
    w_mid, w_late = oscillation(wave.f_e, 3000, 4500), oscillation(wave.f_e, 4500, 6000)
    assert np.all(w_late <= 1.05 * w_mid + 1e-6)
    assert np.all(w_late < 5.0)
    assert np.all(wave.f_e[-1000:, :, 0] < 30.0)
