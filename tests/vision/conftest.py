"""Synthetic laparoscope pairs, rendered once per test session (rendering is the slow part of these tests)."""

import math

import pytest

from console.vision.scope import ScopeHolder, ScopeJoints
from console.vision.synthetic import render_view, synthetic_pair


@pytest.fixture(scope="session")
def pair640():
    """640x480, 10 mm baseline from the scope holder's kinematics, tissue 60-110 mm away."""
    return synthetic_pair(0, width_px=640, height_px=480)


@pytest.fixture(scope="session")
def pair_small():
    """The report's image size (214x162)."""
    return synthetic_pair(1, width_px=214, height_px=162)


@pytest.fixture(scope="session")
def small_rolled_view(pair_small):
    """Second view of ``pair_small``'s scene from the first lens position, only rolled: a pure rotation."""
    q = pair_small.joints1
    T = _holder_T(ScopeJoints(q.pan_rad, q.tilt_rad, q.insertion_m, q.roll_rad + math.radians(6.0)))
    return render_view(pair_small.scene, pair_small.intrinsics, T, noise_seed=99)


def _holder_T(q):
    return ScopeHolder().T_fulcrum_cam(q)
