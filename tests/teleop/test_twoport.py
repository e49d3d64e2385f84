"""Two-port analysis (report 5.1): h-parameters, loop gain, Llewellyn, transparency, delay margin."""

import numpy as np
import pytest

from console.teleop import twoport as tp
from console.teleop.controllers import CONTROLLERS

W = np.geomspace(0.01, 3000.0, 4000)
IDEAL = np.array([[0, 1], [-1, 0]])


def test_direct_delayed_channel_is_not_passive_eta_is_cos_2_omega_t():
    """Anderson & Spong 1989: for H = [[0, e^-sT], [-e^-sT, 0]], Llewellyn's eta(omega) = cos(2 omega T)."""
    for t in (0.001, 0.05, 0.5):
        _, _, eta = tp.llewellyn(tp.direct_channel_h(W, t))
        np.testing.assert_allclose(eta, np.cos(2 * W * t), atol=1e-12)
        assert not np.all(tp.absolutely_stable(tp.direct_channel_h(W, t)))


@pytest.mark.parametrize("t", [0.001, 0.05, 0.5, 2.0])
def test_wave_channel_eta_is_one_for_every_delay(t):
    """Niemeyer & Slotine: h11 = b tanh(sT), h12 = -h21 = sech(sT), h22 = tanh(sT)/b; eta = 1, passive."""
    w = W[np.abs(np.cos(W * t)) > 1e-3]  # sech has poles where cos(omega T) = 0
    h = tp.wave_channel_h(w, 20.0, t)
    r11, r22, eta = tp.llewellyn(h)
    np.testing.assert_allclose(eta, 1.0, atol=1e-9)
    np.testing.assert_allclose([r11, r22], 0.0, atol=1e-9)
    assert np.all(tp.absolutely_stable(h))


def test_wave_channel_felt_stiffness_b_over_t_and_felt_mass_b_t():
    """b = 20 N s/m, T = 0.1 s: rigid contact feels like b/T = 200 N/m, free motion like bT = 2 kg."""
    w = np.array([1e-3, 1e-2])
    h = tp.wave_channel_h(w, 20.0, 0.1)
    z_rigid = tp.transmitted_impedance(h, 1e12)
    z_free = tp.transmitted_impedance(h, 0.0)
    np.testing.assert_allclose((z_rigid * 1j * w).real, 200.0, rtol=1e-4)  # Z = k / s
    np.testing.assert_allclose((z_free / (1j * w)).real, 2.0, rtol=1e-4)  # Z = m s


def test_wave_controller_model_reduces_to_the_wave_channel():
    """Massless devices and a stiff slave damper: the wave controller's h-parameters are the channel's."""
    w = W[W < 10]
    h = tp.h_params(
        "wave",
        {"b_n_s_per_m": 20.0, "kp_n_per_m": 0.0, "kd_n_s_per_m": 1e6},
        w,
        delay_fwd_s=0.1,
        delay_bwd_s=0.1,
        devices=tp.Devices(0.0, 0.0, 0.0, 0.0),
    )
    np.testing.assert_allclose(h, tp.wave_channel_h(w, 20.0, 0.1), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("devices", [tp.Devices(), tp.Devices(2.0, 10.0, 0.3, 1.0)])
def test_ideal_four_channel_is_the_rigid_rod_at_zero_delay(devices):
    """Lawrence 1993: C1 = Zs + Cs, C2 = 1 + C6, C3 = 1 + C5, C4 = -(Zm + Cm) gives H = [[0, 1], [-1, 0]]
    (eq. 5.8) at T = 0, hence Z_t = Z_e for every environment."""
    gains = {
        "m_master_kg": devices.m_master_kg,
        "b_master_n_s_per_m": devices.b_master_n_s_per_m,
        "m_slave_kg": devices.m_slave_kg,
        "b_slave_n_s_per_m": devices.b_slave_n_s_per_m,
        "c5": 0.5,
        "c6": 0.2,
    }
    h = tp.h_params("four_channel", gains, W, devices=devices)
    np.testing.assert_allclose(h, np.broadcast_to(IDEAL, h.shape), atol=1e-9)
    for z_env in (tp.impedance(W, k_n_per_m=500.0), tp.impedance(W, 0.1, 3.0, 1e5)):
        assert np.max(tp.transparency_error(h, z_env)) < 1e-9
    delayed = tp.h_params("four_channel", gains, W, delay_fwd_s=0.01, delay_bwd_s=0.01, devices=devices)
    assert np.max(tp.transparency_error(delayed, tp.impedance(W, k_n_per_m=500.0))) > 0.1


def test_practical_four_channel_is_transparent_at_low_frequency():
    z_env = tp.impedance(W, k_n_per_m=500.0)
    err = tp.transparency_error(tp.h_params("four_channel_practical", None, W), z_env)
    assert np.all(err[W < 1.0] < 0.02)


def test_loop_gain_of_the_ideal_teleoperator_is_eq_5_10():
    """With H ideal, eq. 5.9 reduces to G = -e^{-sT} Z_env / Z_op (eq. 5.10)."""
    z_op, z_env = tp.impedance(W, 0.5, 8.0, 300.0), tp.impedance(W, k_n_per_m=2000.0)
    h = np.broadcast_to(IDEAL.astype(complex), (len(W), 2, 2))
    g = tp.loop_gain(h, z_op, z_env, W, delay_s=0.02)
    np.testing.assert_allclose(g, -np.exp(-1j * W * 0.02) * z_env / z_op, rtol=1e-12)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_has_a_two_port_that_tracks_at_low_frequency(name):
    """Slow motion passes through: h21 -> -1 (the slave follows, eq. 5.8) for every law."""
    h = tp.h_params(name, None, np.array([1e-3]))
    assert h[0, 1, 0] == pytest.approx(-1.0, abs=1e-3)


def test_kff_delay_margin_shrinks_with_environment_stiffness():
    z_op = tp.impedance(W, 0.5, 8.0, 300.0)
    margins = []
    for k in (200.0, 500.0, 2000.0, 1e4):
        h0 = tp.h_params("kff", None, W)
        l0 = -tp.loop_gain(h0, z_op, tp.impedance(W, k_n_per_m=k))
        assert tp.encirclements(l0) == 0
        margins.append(tp.delay_margin_s(l0, W))
    assert np.all(np.diff(margins) < 0)
    assert margins[-1] < 0.005


def test_nyquist_scan_agrees_with_the_phase_margin_formula_for_kff():
    """KFF's delay enters as a factor of the loop gain, so the Nyquist scan over delays and the crossover
    formula T = pm / omega_c must agree (500 N/m tissue)."""
    w = np.linspace(0.05, 400.0, 40000)
    z_op, z_env = tp.impedance(w, 0.5, 8.0, 300.0), tp.impedance(w, k_n_per_m=500.0)
    l0 = -tp.loop_gain(tp.h_params("kff", None, w), z_op, z_env)
    margin = tp.delay_margin_s(l0, w)
    scanned = tp.max_stable_delay_s("kff", None, z_op, z_env, w, np.arange(0.0, 0.04, 0.0005))
    assert 0.01 < margin < 0.03
    assert scanned == pytest.approx(margin, abs=0.0006)


def test_wave_controller_loop_stays_stable_for_long_delays():
    w = np.linspace(0.05, 4000.0, 400000)
    z_op, z_env = tp.impedance(w, 0.5, 8.0, 300.0), tp.impedance(w, k_n_per_m=1e4)
    delays = np.array([0.0, 0.01, 0.05, 0.1, 0.25, 0.5])
    assert tp.max_stable_delay_s("wave", None, z_op, z_env, w, delays) == np.inf
    assert np.isfinite(tp.max_stable_delay_s("kff", None, z_op, z_env, w, delays))


def test_passivity_layer_has_no_linear_model():
    with pytest.raises(ValueError, match="no linear two-port"):
        tp.h_params("kff+tdpa", None, W)


# The loop's stability under delay, three ways: the root count, the crossing formula, the simulator.

WIDE = np.geomspace(0.01, 1e4, 100000)
HAND = tp.impedance(WIDE, 0.5, 8.0, 300.0)


def test_root_count_finds_known_roots_through_a_pole_at_the_origin_and_growth():
    s = 1j * WIDE
    assert tp.rhp_root_count((s - 1.0) * (s + 2.0) / s, WIDE) == 1
    assert tp.rhp_root_count((s**2 - 2 * s + 5.0) * (s + 3.0) / s**2, WIDE) == 2
    assert tp.rhp_root_count((s + 1.0) ** 3 / s, WIDE) == 0
    delayed = (s + 1.0) + 0.5 * np.exp(-0.3 * s)  # |b/a| < 1 everywhere: no root can cross
    assert tp.rhp_root_count(delayed, WIDE, far=s + 1.0) == 0
    with pytest.raises(ValueError, match="not an integer"):
        short = np.linspace(0.01, 1.0, 500)
        tp.rhp_root_count((1j * short - 1.0) / (1j * short / 0.05 + 1.0) ** 3, short)
    with pytest.raises(ValueError, match="too coarse"):
        hand = tp.impedance(W, 0.5, 8.0, 300.0)
        tp.max_stable_delay_s("kff", None, hand, tp.impedance(W, k_n_per_m=500.0), W, [0.0, 2.0])


def test_root_count_refuses_a_grid_that_misses_the_dynamics_or_the_delay():
    """Roots beyond the grid's ends, a delayed term the grid cannot follow: an error, never a wrong count.
    ``s + 1 + 2 e^{-sT}`` gains its first two right-half-plane roots at T = 2 pi / (3 sqrt 3) = 1.209 s."""
    s = 1j * WIDE
    for f in (s - 0.005, s - 2e4):  # a root below the grid's start, one above its end
        with pytest.raises(ValueError, match="asymptote"):
            tp.rhp_root_count(f, WIDE)
    fine = np.geomspace(0.01, 1e4, 400000)
    sf = 1j * fine
    counts = [tp.rhp_root_count(sf + 1 + 2 * np.exp(-t * sf), fine, far=sf + 1) for t in (1.0, 1.3)]
    assert counts == [0, 2]
    coarse = np.linspace(0.01, 1e4, 200000)
    sc = 1j * coarse
    with pytest.raises(ValueError, match="too coarse"):
        tp.rhp_root_count(sc + 1 + 2 * np.exp(-20 * sc), coarse, far=sc + 1)
    short = np.geomspace(0.01, 50, 20000)  # P+d force feedback's dynamics reach past 50 rad/s
    with pytest.raises(ValueError, match="asymptote"):
        tp.loop_delay_margin_s("peff", None, tp.impedance(short, 0.5, 8.0, 300.0),
                               tp.impedance(short, k_n_per_m=500.0), short)  # fmt: skip


def test_kff_with_no_operator_impedance_is_unstable_at_zero_delay():
    """The free master on a 2 kN/m tissue: the characteristic polynomial of the undelayed loop,
    ``(m_m s^2 + b_m s)(m_s s^2 + (b_s + kd) s + kp + k) + kf k (kd s + kp)``, has two roots in the right
    half-plane. The root count agrees, both margins say nan, while the bare crossing formula on ``-G`` still
    gives a number (it assumes a stable loop)."""
    from console.teleop.controllers import validate_gains

    g, dev, k = validate_gains("kff", None), tp.Devices(), 2000.0
    master = np.array([dev.m_master_kg, dev.b_master_n_s_per_m, 0.0])
    slave = np.array([dev.m_slave_kg, dev.b_slave_n_s_per_m + g["kd_n_s_per_m"], g["kp_n_per_m"] + k])
    poly = np.polyadd(np.polymul(master, slave), g["kf"] * k * np.array([g["kd_n_s_per_m"], g["kp_n_per_m"]]))
    roots = np.roots(poly)
    assert np.sum(roots.real > 0) == 2
    z_op, z_env = np.zeros_like(WIDE), tp.impedance(WIDE, k_n_per_m=k)
    a, b = tp.characteristic("kff", None, z_op, z_env, WIDE)
    assert tp.rhp_root_count(a + b, WIDE) == 2
    assert np.isnan(tp.loop_delay_margin_s("kff", None, z_op, z_env, WIDE))
    assert np.isnan(tp.max_stable_delay_s("kff", None, z_op, z_env, WIDE, [0.0, 0.005]))
    assert np.isfinite(tp.delay_margin_s(-tp.loop_gain(tp.h_params("kff", None, WIDE), z_op, z_env), WIDE))


def test_the_ideal_four_channel_coupling_loses_stability_at_any_delay():
    """Transparent at every frequency, the undelayed loop without an operator is stable, but its delayed term
    does not die out (a neutral loop): any delay destabilizes it."""
    z_op, z_env = np.zeros_like(WIDE), tp.impedance(WIDE, k_n_per_m=500.0)
    assert tp.loop_delay_margin_s("four_channel", None, z_op, z_env, WIDE) == 0.0
    assert tp.max_stable_delay_s("four_channel", None, z_op, z_env, WIDE, [0.0, 0.001]) == 0.0


def _simulated_growth(name: str, k: float, round_trips_s, dt_s: float = 1e-4) -> np.ndarray:
    """Growth rate (1/s) of the contact oscillation in the time domain (step ``dt_s``, round trip
    ``d_fwd + d_bwd + 1`` samples) after a 2 mm nudge from rest in contact; inf where contact was lost."""
    from console.sim.onedof import OneDofPlant, simulate
    from console.sim.sweep import growth_rate

    plant = OneDofPlant(x_wall_m=0.0, k_env_n_per_m=k)
    rest = simulate(name, n_steps=10000, x_d=np.full(10000, 0.2), plant=plant)  # the contact equilibrium
    total = np.round(np.asarray(round_trips_s) / dt_s).astype(int) - 1
    n, every = round(5.0 / dt_s), round(1e-3 / dt_s)
    r = simulate(
        name, n_steps=n, dt_s=dt_s, x_d=np.full(n, 0.2), plant=plant, delay_fwd=total // 2,
        delay_bwd=total - total // 2, x0_m=rest.x_m[-1, 0] + 0.002, x0_s=rest.x_s[-1, 0], record_every=every,
    )  # fmt: skip
    lost = ~np.all(r.x_s[..., 0] > 0, axis=0)
    return np.where(lost, np.inf, growth_rate(r.v_s[..., 0], 1e-3, 1.0)[0])


MARGINS_MS = {  # round trip, hand 0.5 kg / 8 N s/m / 300 N/m, default gains
    ("kff", 500.0): 16.56,
    ("kff", 2000.0): 3.42,
    ("peff", 500.0): 82.79,
    ("peff", 2000.0): 87.85,
    ("kff_rsc", 500.0): 35.40,
    ("kff_rsc", 2000.0): 28.36,
}


@pytest.mark.parametrize(("name", "k"), list(MARGINS_MS))
def test_delay_margin_agrees_three_ways(name, k):
    """The crossing formula, the root count on a 0.5 ms grid of delays and a bisection of the simulator
    (stable 1 ms below, growing 1 ms above, at a 0.1 ms step) give one margin for KFF, P+d force feedback
    and KFF with remote site compliance on two tissues. For KFF the delay is a factor of ``G`` and the bare
    formula on ``-G`` agrees too; for P+d it also enters ``h11``, where a Nyquist test of ``-G`` alone
    misses the zeros of ``h11 + Z_op`` that the delay moves."""
    z_env = tp.impedance(WIDE, k_n_per_m=k)
    margin = tp.loop_delay_margin_s(name, None, HAND, z_env, WIDE)
    assert margin * 1e3 == pytest.approx(MARGINS_MS[(name, k)], abs=0.01)
    step = 5e-4
    grid = np.arange(0.0, 0.12, step)
    scanned = tp.max_stable_delay_s(name, None, HAND, z_env, WIDE, grid)
    assert scanned <= margin < scanned + step
    if name == "kff":
        l0 = -tp.loop_gain(tp.h_params(name, None, WIDE), HAND, z_env)
        assert tp.delay_margin_s(l0, WIDE) == pytest.approx(margin, rel=1e-6)
    below, above = _simulated_growth(name, k, [margin - 1e-3, margin + 1e-3])
    assert below < 0 < above


@pytest.mark.parametrize(
    ("name", "stable_ms", "growing_ms"),
    [("kff", 15, 17), ("kff_rsc", 34, 36), ("peff", 77, 80)],
)
def test_at_the_consoles_1_khz_the_margins_are_what_the_readme_says(name, stable_ms, growing_ms):
    """500 N/m, the hand on the master: sampling at 1 kHz costs KFF and KFF+RSC under one sample of their
    continuous margins (16.56 and 35.40 ms) and P+d force feedback about 4 ms (82.79 ms continuous)."""
    below, above = _simulated_growth(name, 500.0, [stable_ms * 1e-3, growing_ms * 1e-3], dt_s=1e-3)
    assert below < 0 < above
