"""``f_min_n = 0`` asks for no least contact force: the safety layer must not keep (or seek) contact then.

Before, the contact latch closed at F = 0 in free space and the layer pushed the tool toward the tissue at
``tau_m`` whenever it retracted (free-space pointing: ~1,900 interventions in 4 s, tracking RMS 9 mm).
"""

from __future__ import annotations

import numpy as np
import pytest

from console.safety import hybrid
from console.sim.experiment import run_experiment

P = hybrid.SafetyParams(m_kg=0.5, tau_max_n=20.0, k_min_n_per_m=100.0, k_max_n_per_m=1e4, f_min_n=0.0,
                        f_max_n=5.0, substeps=1)  # fmt: skip


def test_free_space_retraction_is_not_pushed_back_with_f_min_zero():
    state = hybrid.SafetyState.initial()
    for v in (-0.2, -0.05, 0.0, 0.05):  # retracting, still, approaching slowly; no contact force
        tau, state, hit = hybrid.step(P, state, v, 0.0, -3.0, 1e-3)
        assert float(tau) == -3.0 and not bool(hit) and not bool(state.in_contact)
    # the float law (the loop's) says the same
    assert hybrid.step_floats(P, False, -0.2, 0.0, -3.0, 1e-3) == (-3.0, False, False)
    assert not P.keeps_contact


def test_in_contact_with_f_min_zero_the_tool_may_still_leave():
    state = hybrid.SafetyState.initial((), in_contact=True)
    tau, _, hit = hybrid.step(P, state, -0.3, 0.5, -10.0, 1e-3)  # pulling off a lightly touched surface
    assert float(tau) == -10.0 and not bool(hit)


def test_the_smallest_positive_f_min_still_keeps_contact():
    p = hybrid.SafetyParams(**{**P.__dict__, "f_min_n": 0.1})
    assert p.keeps_contact
    tau, state, hit = hybrid.step(p, hybrid.SafetyState.initial(), -0.5, 0.2, -20.0, 1e-3)
    assert bool(state.in_contact) and bool(hit) and float(tau) > -20.0  # retreat braked to keep 0.1 N
    # and in free space it does nothing: the latch closes only on a measured force of at least F_min
    tau, state, hit = hybrid.step(p, hybrid.SafetyState.initial(), -0.5, 0.0, -3.0, 1e-3)
    assert float(tau) == -3.0 and not bool(hit) and not bool(state.in_contact)


@pytest.mark.parametrize("f_min_n", [0.0, 0.1])
def test_free_space_pointing_is_untouched_by_the_layer(f_min_n):
    base = run_experiment("pointing", controller="kff_rsc")
    out = run_experiment("pointing", controller="kff_rsc", config_patch={"safety": {"f_min_n": f_min_n}})
    assert out["safety_override_samples"] == base["safety_override_samples"] == 0
    assert out["position_rms_m"] == pytest.approx(base["position_rms_m"], rel=1e-9)
    assert out["final_mode"] == "following"
    assert np.isfinite(out["position_rms_m"]) and out["position_rms_m"] < 1e-3
