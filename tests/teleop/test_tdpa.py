"""Time-domain passivity observer and controller (Hannaford & Ryu 2002), one-port and two-port."""

import numpy as np
import pytest

from console.sim.onedof import OneDofPlant, simulate
from console.teleop.controllers import tdpa

K_WALL = 30000.0  # N/m
X_WALL = 0.09  # m
X_DROP = 0.14  # m
G = 9.81


def bounce_apexes(dt: float, observer: str, t_end: float = 3.0) -> np.ndarray:
    """A 1 kg mass dropped onto a sampled virtual wall (force held over each sample, motion exact).

    ``observer``: "none" (plain wall), "delivered" (E += f(k-1) (x(k) - x(k-1)), the energy the held force
    actually delivered) or "same_sample" (E += f(k) v(k) dt)."""
    x, v, e, f_prev, x_prev = X_DROP, 0.0, 0.0, 0.0, X_DROP
    apexes = []
    for _ in range(round(t_end / dt)):
        if observer == "delivered":
            e = float(tdpa.observe(e, f_prev, x - x_prev))
        f = K_WALL * max(X_WALL - x, 0.0)
        if observer == "same_sample":
            e -= f * v * dt
        if observer != "none":
            f -= float(tdpa.damping(np.array(e), np.array(v), dt)) * v
        acc = f - G
        x_prev, x, v_new = x, x + v * dt + 0.5 * acc * dt * dt, v + acc * dt
        if v > 0 >= v_new:
            apexes.append(x_prev + v * v / (2 * G))
        v, f_prev = v_new, f
    return np.array(apexes)


def test_plain_sampled_stiff_wall_rebounds_higher_every_bounce():
    """K = 30000 N/m, m = 1 kg, 1 ms: the held force makes energy; apex 0.157 m after the first bounce and
    ~0.36 m by the sixth."""
    a = bounce_apexes(1e-3, "none")
    assert np.all(np.diff(a[:6]) > 0)
    assert a[0] == pytest.approx(0.157, abs=0.001)
    assert a[5] == pytest.approx(0.361, abs=0.01)


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 3e-3])
def test_passivity_controller_keeps_the_apex_from_rising(dt):
    """With the observer on delivered energy and alpha = -E/(v^2 dt) the apex stays at the drop height."""
    assert bounce_apexes(dt, "none")[1] > 0.17
    a = bounce_apexes(dt, "delivered")
    assert len(a) > 5
    assert a.max() <= X_DROP + 1e-6
    assert a.min() >= X_DROP - 0.005, "the controller dissipates only the deficit, not the drop energy"


@pytest.mark.parametrize("dt", [1e-3, 3e-3])
def test_same_sample_observer_misses_the_wall_energy(dt):
    """E += f(k) v(k) dt does not see what the held force delivers between samples: the apex still rises."""
    assert bounce_apexes(dt, "same_sample").max() > X_DROP + 0.1


def test_damping_only_acts_on_a_deficit_and_respects_its_cap():
    e = np.array([-1.0, 1.0, -1.0, -1.0])
    v = np.array([0.5, 0.5, 0.0, 1e-3])
    alpha = tdpa.damping(e, v, 1e-3, alpha_max=1e4)
    np.testing.assert_allclose(alpha, [4000.0, 0.0, 0.0, 1e4])


def test_two_port_layer_stabilizes_kff_where_kff_diverges():
    """KFF on 2000 N/m tissue with a 41 ms round trip diverges; with the passivity network (energies
    exchanged through the channel) the same contact settles."""
    n = 4000
    kw = dict(
        n_steps=n,
        x_d=np.full(n, 0.03),
        plant=OneDofPlant(x_wall_m=0.02, k_env_n_per_m=2000.0),
        delay_fwd=20,
        delay_bwd=20,
    )
    plain, layered = simulate("kff", **kw), simulate("kff+tdpa", **kw)
    assert np.ptp(plain.f_e[-1000:]) > 100.0
    assert np.ptp(layered.f_e[-1000:]) < 0.1
    assert layered.f_e[-1, 0] == pytest.approx(layered.f_h[-1, 0], rel=0.01), "force still fed back"
    assert plain.energy_j.min() < -10.0
    assert layered.energy_j.min() > -0.05


def test_layer_leaves_a_passive_controller_alone():
    """The wave controller is passive already: the layer never acts and the runs coincide."""
    n = 1500
    kw = dict(n_steps=n, x_d=0.03 * np.minimum(np.arange(n) / 500, 1.0), delay_fwd=30, delay_bwd=30)
    a, b = simulate("wave", **kw), simulate("wave+tdpa", **kw)
    np.testing.assert_allclose(a.f_e, b.f_e, atol=1e-9)


def test_the_damping_cap_range_stops_where_the_explicit_damping_would_diverge():
    """alpha_max up to 2 M / dt (1000 N s/m for the 0.5 kg master at 1 kHz) keeps a stiff, delayed KFF run
    finite; a larger cap is refused by the gains schema instead of diverging to NaN."""
    from console.teleop.controllers import validate_gains

    with pytest.raises(ValueError, match="alpha_max"):
        validate_gains("kff+tdpa", {"alpha_max_n_s_per_m": 2500.0})
    plant = OneDofPlant(k_env_n_per_m=1e4, x_wall_m=0.01)
    x_d = 0.03 * np.minimum(np.arange(3000) / 1000, 1.0)
    r = simulate("kff+tdpa", {"alpha_max_n_s_per_m": 1000.0}, plant, n_steps=3000, x_d=x_d, delay_fwd=20,
                 delay_bwd=20)  # fmt: skip
    assert np.all(np.isfinite(r.f_e)) and np.all(np.isfinite(r.x_s))


def _slave_book(r, n: int, d_fwd: int) -> np.ndarray:
    """``W_s(k) = E_m_in(k - T_f) - E_s_out(k)`` from the records: each port's energy in and out (the force
    held over a sample times the displacement it produced)."""
    fm, fs, xm, xs = (a.reshape(n) for a in (r.f_m, r.f_s, r.x_m, r.x_s))
    de_m, de_s = fm[:-1] * np.diff(xm), -fs[:-1] * np.diff(xs)
    m_in, s_out = np.cumsum(np.maximum(de_m, 0)), np.cumsum(np.maximum(-de_s, 0))
    return m_in[: len(m_in) - d_fwd] - s_out[d_fwd:]


def test_the_network_energy_dips_from_the_first_free_space_motion_and_not_on_a_slow_approach():
    """KFF's master port takes energy in only against the felt force, so in free space the slave's side
    is in deficit from the first samples of motion, long before contact, and the reported network energy
    ends below zero after a fast approach; a larger damping cap does not shrink it. A slow approach into
    the same tissue does not dip."""
    n, d = 6000, 10
    t = np.arange(n) * 1e-3
    plant = OneDofPlant(k_env_n_per_m=2e3, x_wall_m=0.05)
    x_d = np.minimum(0.05 * t, 0.07)
    ends = {}
    for cap in (100.0, 500.0):
        r = simulate("kff+tdpa", {"alpha_max_n_s_per_m": cap}, plant, n_steps=n, x_d=x_d, delay_fwd=d,
                     delay_bwd=d)  # fmt: skip
        w_s = _slave_book(r, n, d)
        contact = int(np.argmax(r.f_e.reshape(n) > 0))
        assert contact > 500 and np.all(w_s[100 : contact - d] < 0)  # in deficit before any contact
        ends[cap] = r.energy_j.reshape(n)[-1]
    assert ends[500.0] < ends[100.0] < -0.005
    slow_plant = OneDofPlant(k_env_n_per_m=2e3, x_wall_m=0.004)
    r = simulate("kff+tdpa", None, slow_plant, n_steps=n, x_d=np.minimum(0.002 * t, 0.024), delay_fwd=d,
                 delay_bwd=d)  # fmt: skip
    assert np.max(r.f_e) > 1.0, "the slow approach presses the tissue too"
    assert r.energy_j.reshape(n)[-1] > -2e-4
