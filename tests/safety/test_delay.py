"""The force-bounding layer under teleoperation delay (report 6.4: a low-level controller under the
master-slave loop). KFF on a stiff wall goes unstable with delay; the layer, local to the slave and free of
delay, keeps the contact force bounded whatever the delayed loop commands."""

from collections import deque

import numpy as np
import pytest

from console.safety import SafetyParams, make_onedof_filter
from console.safety.contact_model import step_contact_scalar

DT_S = 1e-3
K_ENV = 1000.0
BOUNDS = SafetyParams(
    m_kg=1.0, tau_max_n=80.0, k_min_n_per_m=500.0, k_max_n_per_m=K_ENV, f_min_n=0.5, f_max_n=10.0
)


def _kff_loop(delay_samples: int, safety, n_steps: int = 3000):
    """Minimal delayed KFF teleoperator: the operator's hand drives the master toward a path 3 cm into the
    wall; the slave PD tracks the delayed master; the master feels the delayed measured force (report 5.2.1).
    The slave and its wall are integrated exactly (:mod:`console.safety.contact_model`); the actuator
    saturates at 80 N with or without the layer, so the comparison is about the layer alone.

    Returns the contact forces and their in-sample peaks."""
    m_m, b_m, m_h, b_h, k_h = 0.5, 2.0, 0.5, 8.0, 300.0
    kp, kd, kf = 2000.0, 60.0, 1.0
    x_w = 0.05
    x_m = v_m = x_s = v_s = 0.0
    # Forward: the slave reads what the master sent delay_samples ago; backward: the master reads the force
    # measured at the end of the sample delay_samples + 1 ago (round trip 2 delay + 1, as in console.sim).
    fwd = deque([(0.0, 0.0)] * delay_samples)
    bwd = deque([0.0] * (delay_samples + 1))
    forces, peaks = [], []
    for k in range(n_steps):
        x_d = min(0.1 * k * DT_S, x_w + 0.03)
        f_e = K_ENV * max(x_s - x_w, 0.0)
        # Master and hand, semi-implicit at 1 kHz (soft: 300 N/m on 1 kg).
        f_m = kf * bwd.popleft()
        f_h = k_h * (x_d - x_m) - b_h * v_m
        v_m += DT_S * (f_h - f_m - b_m * v_m) / (m_m + m_h)
        x_m += DT_S * v_m
        fwd.append((x_m, v_m))
        xm_del, vm_del = fwd.popleft()
        f_cmd = kp * (xm_del - x_s) + kd * (vm_del - v_s)
        f_s = float(np.clip(safety(x_s, v_s, f_e, f_cmd, DT_S), -80.0, 80.0))
        pen, v_s, pen_hi, _ = step_contact_scalar(x_s - x_w, v_s, f_s, DT_S, 1.0, K_ENV)
        x_s = pen + x_w
        bwd.append(K_ENV * max(x_s - x_w, 0.0))
        forces.append(K_ENV * max(pen, 0.0))
        peaks.append(K_ENV * max(pen_hi, 0.0))
    return np.array(forces), np.array(peaks)


def _off(x_s, v_s, f_e, f_cmd, dt):
    return f_cmd


@pytest.mark.parametrize("delay_ms", [50, 100])
def test_layer_bounds_the_force_where_delayed_kff_overshoots(delay_ms):
    """Own minimal KFF loop: without the layer the peak force exceeds F_max = 10 N by far; with the layer
    below the slave, the force stays in [F_min, F_max] once in contact (eq. 6.23)."""
    delay = round(1e-3 * delay_ms / DT_S)
    _, bare = _kff_loop(delay, _off)
    assert bare.max() > 5.0 * BOUNDS.f_max_n
    forces, peaks = _kff_loop(delay, make_onedof_filter(BOUNDS))
    assert peaks.max() <= BOUNDS.f_max_n * 1.01
    touched = np.argmax(forces >= BOUNDS.f_min_n)
    assert touched > 0 and forces[touched:].min() >= BOUNDS.f_min_n * 0.99


def test_layer_on_the_onedof_simulator_hook():
    """The same through the simulator's hook ``safety(x_s, v_s, F_e, F_cmd, dt)``, batched over delays."""
    onedof = pytest.importorskip("console.sim.onedof")
    n = 3000
    t = np.arange(n) * DT_S
    x_d = np.minimum(0.1 * t, 0.08)[:, None]
    delays = np.array([[20], [50], [100]])
    plant = onedof.OneDofPlant(k_env_n_per_m=K_ENV)

    def saturate(x_s, v_s, f_e, f_cmd, dt):
        return np.clip(f_cmd, -80.0, 80.0)

    kw = dict(plant=plant, n_steps=n, x_d=x_d, delay_fwd=delays, delay_bwd=delays)
    bare = onedof.simulate("kff", safety=saturate, **kw)
    assert np.all(bare.f_e.max(axis=0) > 5.0 * BOUNDS.f_max_n)
    hook = make_onedof_filter(BOUNDS)
    bounded = onedof.simulate("kff", safety=hook, **kw)
    assert bounded.f_e.max() <= BOUNDS.f_max_n * 1.01
    assert hook.intervention_samples.min() > 0
