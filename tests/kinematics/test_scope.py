"""The 4-DOF scope holder about its own trocar: FK/IK round trip, the trocar on the scope's axis, limits, the
live arm's placement beside the instrument's trocar."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from console.kinematics.scope import LIVE_SCOPE, LIVE_SCOPE_HOME, ScopeHolder, ScopeJoints, in_view
from console.vision import scope as vision_scope


def _random_joints(rng, holder: ScopeHolder) -> ScopeJoints:
    p = holder.max_pivot_rad
    lo, hi = holder.insertion_range_m
    return ScopeJoints(rng.uniform(-p, p), rng.uniform(-p, p), rng.uniform(lo, hi), rng.uniform(-3.1, 3.1))


@pytest.mark.parametrize("lens_deg", [0.0, 30.0, 45.0])
def test_fk_ik_round_trip_over_the_workspace(lens_deg):
    holder = replace(LIVE_SCOPE, lens_angle_rad=math.radians(lens_deg))
    rng = np.random.default_rng(18)
    for _ in range(500):
        q = _random_joints(rng, holder)
        T = holder.T_fulcrum_cam(q)
        back = holder.joints_for_pose(T)
        np.testing.assert_allclose(
            [back.pan_rad, back.tilt_rad, back.insertion_m, back.roll_rad],
            [q.pan_rad, q.tilt_rad, q.insertion_m, q.roll_rad], atol=1e-12,
        )  # fmt: skip
        np.testing.assert_allclose(holder.T_fulcrum_cam(back), T, atol=1e-12)
        lens = holder.joints_for_lens(T[:3, 3], q.roll_rad)
        assert lens.insertion_m == pytest.approx(q.insertion_m, abs=1e-12)


def test_the_trocar_stays_on_the_scopes_axis():
    rng = np.random.default_rng(7)
    trocar = LIVE_SCOPE.T_fulcrum_trocar[:3, 3]
    for _ in range(500):
        q = _random_joints(rng, LIVE_SCOPE)
        T = LIVE_SCOPE.T_fulcrum_shaft(q)
        lens, axis = T[:3, 3], T[:3, 2]
        # The trocar is on the shaft's line, insertion behind the lens.
        np.testing.assert_allclose(lens - q.insertion_m * axis, trocar, atol=1e-12)


def test_the_lens_angle_tilts_the_view_about_the_cameras_x_axis():
    q = ScopeJoints(0.1, -0.2, 0.08, 0.3)
    T0 = LIVE_SCOPE.T_fulcrum_cam(q)
    T30 = replace(LIVE_SCOPE, lens_angle_rad=math.radians(30.0)).T_fulcrum_cam(q)
    np.testing.assert_allclose(T30[:3, 3], T0[:3, 3])  # same lens
    np.testing.assert_allclose(T30[:3, 0], T0[:3, 0], atol=1e-15)  # same camera x
    assert math.degrees(math.acos(T30[:3, 2] @ T0[:3, 2])) == pytest.approx(30.0)


def test_the_live_scopes_trocar_sits_beside_the_instruments_and_looks_at_the_site():
    trocar = LIVE_SCOPE.T_fulcrum_trocar
    assert np.linalg.norm(trocar[:3, 3]) == pytest.approx(0.05)
    assert trocar[2, 3] == 0.0  # on the abdominal wall, as the instrument's fulcrum
    T = LIVE_SCOPE.T_fulcrum_cam(LIVE_SCOPE_HOME)
    # The optical axis passes through the tissue patch's centre, and the resting tool tip is in view.
    to_patch = np.array([0.0, 0.0, 0.12]) - T[:3, 3]
    np.testing.assert_allclose(to_patch / np.linalg.norm(to_patch), T[:3, 2], atol=1e-12)
    assert in_view(T, [0.0, 0.0, 0.10], 68.0)
    assert not in_view(T, [0.0, 0.0, -0.10], 68.0)  # outside the body, behind the lens


def test_in_view_is_the_circular_field_of_view():
    T = np.eye(4)
    half = math.radians(34.0)
    assert in_view(T, [math.tan(half - 1e-3), 0.0, 1.0], 68.0)
    assert not in_view(T, [0.0, math.tan(half + 1e-3), 1.0], 68.0)
    assert in_view(T, [0.0, math.tan(half + 1e-3), 1.0], 90.0)


def test_limits_are_refused_with_the_joint_named():
    with pytest.raises(ValueError, match="pivot pan_rad"):
        LIVE_SCOPE.T_fulcrum_cam(ScopeJoints(0.8, 0.0, 0.06, 0.0))
    assert "insertion_m" in LIVE_SCOPE.limit_error(ScopeJoints(0.0, 0.0, 0.01, 0.0))
    assert "roll_rad" in LIVE_SCOPE.limit_error(ScopeJoints(0.0, 0.0, 0.06, 4.0))
    assert "finite" in LIVE_SCOPE.limit_error(ScopeJoints(math.nan, 0.0, 0.06, 0.0))
    assert LIVE_SCOPE.limit_error(LIVE_SCOPE_HOME) is None


def test_the_vision_holder_still_pivots_about_the_instruments_fulcrum():
    """console.vision.scope's default holder is the one the reconstruction code always used."""
    q = ScopeJoints(0.1, 0.2, 0.12, 0.05)
    T = vision_scope.ScopeHolder().T_fulcrum_cam(q)
    R = vision_scope.rot_y(0.1) @ vision_scope.rot_x(0.2) @ vision_scope.rot_z(0.05)
    np.testing.assert_array_equal(T[:3, :3], R)
    np.testing.assert_array_equal(T[:3, 3], R @ np.array([0.0, 0.0, 0.12]))
