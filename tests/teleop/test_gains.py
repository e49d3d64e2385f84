"""Controller registry and gain schemas."""

import numpy as np
import pytest

from console.teleop.controllers import CONTROLLERS, gain_specs, get_controller, validate_gains
from console.teleop.gains import GainSpec

NAMES = ("pd", "peff", "kff", "rsc", "kff_rsc", "wave", "four_channel", "four_channel_practical")
UNIT_SUFFIXES = ("_n_per_m", "_n_s_per_m", "_kg", "_n")


def test_registry_names_are_exactly_the_reports_family():
    assert tuple(CONTROLLERS) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_every_gain_has_a_unit_suffix_or_is_dimensionless(name):
    for spec in CONTROLLERS[name].gains_schema:
        assert isinstance(spec, GainSpec)
        assert spec.name.endswith(UNIT_SUFFIXES) or spec.unit == "1", spec
        assert spec.min <= spec.default <= spec.max
        assert spec.help


@pytest.mark.parametrize("name", NAMES)
def test_defaults_validate(name):
    g = validate_gains(name)
    assert set(g) == {s.name for s in gain_specs(name)}


def test_out_of_range_gain_names_the_gain_and_its_range():
    with pytest.raises(ValueError, match=r"kff: gain kf = 11.0 outside the allowed range \[0, 10\]"):
        validate_gains("kff", {"kf": 11.0})
    with pytest.raises(ValueError, match=r"b_n_s_per_m .* \[0.1, 10000\] N s/m"):
        validate_gains("wave", {"b_n_s_per_m": 0.0})


def test_non_finite_gain_is_rejected():
    with pytest.raises(ValueError, match="kp_n_per_m"):
        validate_gains("pd", {"kp_n_per_m": float("nan")})


def test_unknown_gain_lists_the_known_ones():
    known = r"known: \['kd_n_s_per_m', 'kp_n_per_m'\]"
    with pytest.raises(ValueError, match=r"unknown gain\(s\) \['kp'\]; " + known):
        validate_gains("pd", {"kp": 1.0})


def test_array_gains_are_checked_elementwise_for_a_sweep():
    g = validate_gains("pd", {"kp_n_per_m": np.array([[100.0], [200.0]])})
    assert g["kp_n_per_m"].shape == (2, 1)
    with pytest.raises(ValueError, match="kp_n_per_m"):
        validate_gains("pd", {"kp_n_per_m": np.array([100.0, -1.0])})


def test_tdpa_suffix_wraps_any_controller_and_adds_its_gain():
    for name in NAMES:
        c = get_controller(f"{name}+tdpa")
        assert c.name == f"{name}+tdpa"
        assert c.tag == CONTROLLERS[name].tag
        assert "alpha_max_n_s_per_m" in validate_gains(c.name)


def test_unknown_controller_is_refused():
    with pytest.raises(ValueError, match="unknown controller 'rate'"):
        get_controller("rate")
