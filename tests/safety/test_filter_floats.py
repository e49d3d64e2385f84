"""The force bound's float path for one tool tip (multidof / hybrid) against the array law."""

import numpy as np
import pytest

from console.safety import hybrid
from console.safety.hybrid import SafetyParams, SafetyState, step
from console.safety.multidof import filter_cartesian, filter_cartesian_floats

LOOP = SafetyParams(m_kg=0.5, tau_max_n=20.0, k_min_n_per_m=100.0, f_max_n=10.0, substeps=1)
PARAMS = {
    "report": (SafetyParams(), 5e-5),
    "loop": (LOOP, 1e-3),
    "no-contact-phase": (SafetyParams(maintain_contact=False, f_min_n=0.0), 1e-4),
}
#: No float law for these: the array code answers whichever way it is called.
ARRAY_ONLY = {
    "disabled": SafetyParams(enabled=False),
    "smoothed": SafetyParams(smoothing_m_s=0.05),
    "zero-order-hold": SafetyParams(sampled=False),
}
SPECIAL = (np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, -1e300)


def _tip(rng):
    """One tool tip's inputs, now and then a zero, tiny or non-finite entry."""
    n = rng.normal(size=3) * rng.choice([1.0, 1e-3, 0.0], p=[0.8, 0.15, 0.05])
    v = rng.normal(0, 0.3, 3) * rng.choice([1.0, 0.0])
    f_env = -n / max(np.linalg.norm(n), 1e-300) * rng.uniform(-1.0, 15.0)
    f_cmd = rng.normal(0, 15, 3)
    for a in (n, v, f_env, f_cmd):
        if rng.random() < 0.03:
            a[rng.integers(3)] = rng.choice(SPECIAL)
    return v, n, f_env, f_cmd


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    np.testing.assert_array_equal(a, b)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the array law on infinities
@pytest.mark.parametrize("name", list(PARAMS))
def test_the_float_tip_equals_the_array_law(name, monkeypatch):
    """The float path (arrays, lists or tuples in; bool, np.bool_ or 0-d state and release) against the same
    call with the float path switched off: equal to 1e-12 (einsum sums in its own order), same flags."""
    p, dt_s = PARAMS[name]
    rng = np.random.default_rng(41)
    cases = []
    for i in range(1500):
        v, n, f_env, f_cmd = _tip(rng)
        contact, release = bool(rng.random() < 0.5), bool(rng.random() < 0.1)
        in_contact = [np.bool_(contact), contact, np.array(contact)][i % 3]
        release_as = [release, np.bool_(release), np.array(release), int(release)][i % 4]
        cases.append((SafetyState(in_contact), v, n, f_env, f_cmd, release_as))
    fast = [filter_cartesian(p, s, v, n, fe, fc, dt_s, release=r) for s, v, n, fe, fc, r in cases]
    floats = [
        filter_cartesian_floats(p, s, v.tolist(), tuple(n.tolist()), fe.tolist(), fc, dt_s, release=r)
        for s, v, n, fe, fc, r in cases
    ]
    monkeypatch.setattr("console.safety.multidof._filter_floats", lambda *a: None)
    monkeypatch.setattr(hybrid, "_has_float_path", lambda p: False)
    for (s, v, n, fe, fc, r), one, fl in zip(cases, fast, floats, strict=True):
        ref = filter_cartesian(p, s, v, n, fe, fc, dt_s, release=r)
        assert one[0].shape == (3,) and one[0].dtype == float
        np.testing.assert_allclose(one[0], ref[0], rtol=1e-12, atol=1e-12)
        assert one[1].in_contact == ref[1].in_contact and one[2] == ref[2]
        assert type(one[1].in_contact) is np.bool_ and type(one[2]) is np.bool_
        _same(np.array(fl[0]), one[0])  # the floats entry point gives the array call's numbers, to the bit
        assert fl[1].in_contact == one[1].in_contact and fl[2] is bool(one[2])


def test_an_unchanged_contact_phase_keeps_its_state_object():
    p, dt_s = PARAMS["loop"]
    state = SafetyState(np.True_)
    args = (np.array([0.0, 0.0, 0.01]), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -2.0]), np.zeros(3))
    _, same, _ = filter_cartesian(p, state, *args, dt_s)
    assert same is state
    _, released, _ = filter_cartesian(p, state, *args, dt_s, release=True)
    assert released is not state and released.in_contact is np.False_


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("name", list(ARRAY_ONLY))
def test_parameters_without_the_float_law_take_the_array_law(name):
    p = ARRAY_ONLY[name]
    rng = np.random.default_rng(43)
    for _ in range(200):
        v, n, f_env, f_cmd = _tip(rng)
        one = filter_cartesian(p, SafetyState(np.True_), v, n, f_env, f_cmd, 5e-5)
        ref = filter_cartesian(
            p, SafetyState(np.array([True])), v[None], n[None], f_env[None], f_cmd[None], 5e-5
        )
        np.testing.assert_allclose(one[0], ref[0][0], rtol=1e-12, atol=1e-12)
        assert one[1].in_contact == ref[1].in_contact[0] and one[2] == ref[2][0]
        fl = filter_cartesian_floats(p, SafetyState(np.True_), v, n, f_env, f_cmd, 5e-5)
        _same(np.array(fl[0]), one[0])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_parameters_and_sample_times_alternate():
    """The law's constants follow the parameters and the sample time of each call."""
    rng = np.random.default_rng(44)
    pairs = [*PARAMS.values(), (LOOP, 5e-4), (SafetyParams(), 1e-4)]
    calls = [(p, dt, _tip(rng)) for _ in range(200) for p, dt in pairs]
    rng.shuffle(calls)
    fresh = []
    for p, dt, tip in calls:
        hybrid._last_constants = (None, None, None)
        fresh.append(filter_cartesian(p, SafetyState(np.True_), *tip, dt))
    for (p, dt, tip), ref in zip(calls, fresh, strict=True):
        one = filter_cartesian(p, SafetyState(np.True_), *tip, dt)
        _same(one[0], ref[0])
        assert one[2] == ref[2]


@pytest.mark.parametrize("dt_s", [0.0, -1e-3, np.nan, 0.1])
def test_a_bad_sample_time_is_refused_every_time(dt_s):
    p = PARAMS["loop"][0]
    tip = (np.zeros(3), np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
    for _ in range(2):
        with pytest.raises(ValueError):
            filter_cartesian(p, SafetyState(np.False_), *tip, dt_s)
        with pytest.raises(ValueError):
            filter_cartesian_floats(p, SafetyState(np.False_), *tip, dt_s)
        with pytest.raises(ValueError):
            step(p, SafetyState(np.False_), 0.0, 0.0, 0.0, dt_s)
    # Disabled, the layer passes the command through without looking at the sample time.
    f, _, hit = filter_cartesian(ARRAY_ONLY["disabled"], SafetyState(np.False_), *tip, dt_s)
    assert not hit and np.all(f == 0.0)


@pytest.mark.parametrize("name", list(PARAMS))
def test_scalar_step_is_the_batch_step_to_the_bit(name):
    """step() on one state (the float law) and on a batch of one (the array law): the same force."""
    p, h_s = PARAMS[name]
    rng = np.random.default_rng(45)
    for _ in range(3000):
        f, v, cmd = (
            rng.uniform(-5.0, 70.0),
            rng.uniform(-1.5, 1.5) * rng.choice([1.0, 1e-3]),
            rng.uniform(-120, 120),
        )
        contact = bool(rng.random() < 0.5)
        one, s_1, hit_1 = step(p, SafetyState(np.bool_(contact)), v, f, cmd, h_s)
        ref, s_r, hit_r = step(p, SafetyState(np.array([contact])), [v], [f], [cmd], h_s)
        np.testing.assert_allclose(one, ref[0], rtol=1e-12, atol=1e-12)
        assert s_1.in_contact == s_r.in_contact[0] and hit_1 == hit_r[0]
        lo, hi = hybrid.admissible_force_range_floats(p, f, v, h_s)
        lo_r, hi_r = hybrid.admissible_force_range(p, f, v, h_s)
        assert lo == pytest.approx(float(lo_r), rel=1e-12, abs=1e-12)
        assert hi == pytest.approx(float(hi_r), rel=1e-12, abs=1e-12)
