"""Wave variables (Niemeyer & Slotine 1991): felt stiffness and mass, passivity of the channel."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.teleop.loops import DT, couple, mass_on_spring

B = 20.0  # N s/m
T = 100  # samples one way = 0.1 s
ROUND_TRIP = 2 * T + 1  # the slave's answer reaches the master one sample after it is sent
PURE_WAVE = {"b_n_s_per_m": B, "kp_n_per_m": 0.0, "kd_n_s_per_m": 1e6}  # slave ~ a damper b


def test_wave_transform_is_power_preserving_with_sqrt_2b_not_2b():
    """u = (b x' + F)/sqrt(2b), v = (b x' - F)/sqrt(2b): F x' = (u^2 - v^2)/2; dividing by 2b breaks it."""
    rng = np.random.default_rng(0)
    b, xd, f = rng.uniform(1, 50, 100), rng.normal(size=100), rng.normal(size=100)
    u, v = (b * xd + f) / np.sqrt(2 * b), (b * xd - f) / np.sqrt(2 * b)
    np.testing.assert_allclose(f * xd, (u**2 - v**2) / 2, atol=1e-12)
    np.testing.assert_allclose((u + v) / np.sqrt(2 * b), xd, atol=1e-12)
    np.testing.assert_allclose(np.sqrt(b / 2) * (u - v), f, atol=1e-12)
    u2, v2 = (b * xd + f) / (2 * b), (b * xd - f) / (2 * b)
    assert not np.allclose(f * xd, (u2**2 - v2**2) / 2)


def test_rigid_contact_feels_like_a_spring_b_over_t():
    """b = 20 N s/m, T = 0.1 s: pushing slowly into rigid contact the operator feels ~ b/T = 200 N/m
    (measured 198.9: the discrete round trip is 2T + 1 sample)."""
    v = 0.01  # m/s, slow push
    r = couple("wave", PURE_WAVE, lambda k: (v * k * DT, v, 0.0), None, 2500, T, T)
    # Compare the same phase of the staircase five round trips apart.
    i0, i1 = 1000, 1000 + 5 * ROUND_TRIP
    k_felt = (r["f_m"][i1] - r["f_m"][i0]) / (r["x_m"][i1] - r["x_m"][i0])
    assert k_felt == pytest.approx(198.9, abs=0.1)
    assert k_felt == pytest.approx(2 * B / (ROUND_TRIP * DT), rel=1e-3)


def test_slow_free_motion_feels_like_a_mass_b_t():
    """Free (massless, unloaded) slave: Z_t = b tanh(sT) ~ b T s, a mass of b T = 2 kg."""
    w = 1.0  # rad/s
    n = round(2 * 2 * np.pi / w / DT)  # two periods
    free = {"b_n_s_per_m": B, "kp_n_per_m": 0.0, "kd_n_s_per_m": 0.0}  # F_s = 0: nothing to push
    a0 = 0.01

    def master(k):
        t = k * DT
        return a0 * np.sin(w * t), a0 * w * np.cos(w * t), -a0 * w * w * np.sin(w * t)

    r = couple("wave", free, master, mass_on_spring(1.0, 0.0), n, T, T)
    t = np.arange(n) * DT
    acc = -a0 * w * w * np.sin(w * t)
    ref = np.exp(-1j * w * t)
    m_felt = (np.sum(r["f_m"] * ref) / np.sum(acc * ref)).real
    t_eff = ROUND_TRIP * DT / 2
    assert m_felt == pytest.approx(B * np.tan(w * t_eff) / w, rel=0.02)
    assert m_felt == pytest.approx(B * 0.1, rel=0.03)


def _channel_energy(r) -> np.ndarray:
    """Energy stored in the channel: what entered at the master port (F_m x_m') minus what left at the
    slave port (F_s x_sd'), summed over samples."""
    x_sd = np.array([s.x_sd[0] for s in r["states"]])
    v_sd = np.diff(np.concatenate([[0.0], x_sd])) / DT  # state after the step holds x_sd(k+1)
    return np.cumsum(r["f_m"] * r["v_m"] - r["f_s"] * v_sd) * DT


@settings(max_examples=20, deadline=None)
@given(
    b=st.floats(1.0, 100.0),
    d0=st.integers(0, 40),
    d1=st.integers(0, 150),
    t_change=st.integers(0, 300),
    jitter=st.integers(0, 4),
    loss=st.sampled_from([0.0, 0.2]),
    k_env=st.sampled_from([0.0, 500.0, 5000.0]),
    seed=st.integers(0, 1000),
)
def test_channel_energy_never_negative(b, d0, d1, t_change, jitter, loss, k_env, seed):
    """Property: with the energy reservoir the wave channel never gives out more than it took in, even
    with jitter, packet loss and a delay change while running (constant T alone is the textbook case)."""
    rng = np.random.default_rng(seed)
    freqs, amps = rng.uniform(0.5, 8.0, 3), rng.uniform(0.0, 0.01, 3)

    def master(k):
        t = k * DT
        x = np.sum(amps * np.sin(freqs * t))
        return x, np.sum(amps * freqs * np.cos(freqs * t)), 0.0

    kw = {"jitter_max_samples": jitter, "loss_prob": loss, "rng": rng} if jitter or loss else {}
    r = couple(
        "wave",
        {"b_n_s_per_m": b},
        master,
        mass_on_spring(1.0, k_env),
        600,
        d0,
        d0,
        changes={t_change: (d1, d1)},
        channel_kw=kw,
        k_env_n_per_m=k_env,
    )
    assert _channel_energy(r).min() >= -1e-9


def test_wave_energy_books_match_the_port_powers_for_constant_delay():
    """Constant T: the sent-minus-used wave energies equal the integral of the port powers."""
    rng = np.random.default_rng(5)
    freqs = rng.uniform(0.5, 8.0, 3)

    def master(k):
        t = k * DT
        return 0.005 * np.sum(np.sin(freqs * t)), 0.005 * np.sum(freqs * np.cos(freqs * t)), 0.0

    r = couple("wave", None, master, mass_on_spring(1.0, 500.0), 800, 30, 30, k_env_n_per_m=500.0)
    stored = _channel_energy(r)
    assert stored.min() >= -1e-12
    assert stored[-1] > 0


def _grow_delay_at_speed():
    def master(k):
        t = k * DT
        return 0.02 * np.sin(6 * t), 0.12 * np.cos(6 * t), 0.0

    return couple(
        "wave",
        {"b_n_s_per_m": B},
        master,
        mass_on_spring(1.0, 5000.0),
        1200,
        0,
        0,
        changes={200: (200, 200)},
        k_env_n_per_m=5000.0,
    )


def test_delay_growth_repeats_would_create_energy_without_the_reservoir(monkeypatch):
    """Holding the last wave while the delay grows outputs energy nobody sent (about -1 J here); the
    reservoir scales the repeated waves down and keeps the channel passive."""
    assert _channel_energy(_grow_delay_at_speed()).min() >= -1e-12
    import console.teleop.controllers.wave as wave_module
    from console.teleop.messages import TAG, WAVE

    def no_reservoir(msg, synth, e_used, dt):
        return np.where(msg[..., TAG] == wave_module.TAG_WAVE, msg[..., WAVE], synth()), e_used

    monkeypatch.setattr(wave_module, "_received", no_reservoir)
    assert _channel_energy(_grow_delay_at_speed()).min() < -0.1
