"""Intrinsics from the field of view (report 7.1, "Calibration"); the image centre from the circular rim."""

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.vision import Intrinsics, ReconstructionError, estimate_fov_circle, intrinsics_from_fov_image
from console.vision.camera import fit_circle, focal_from_diagonal_fov


def test_focal_length_from_the_diagonal_field_of_view():
    # 640x480: half-diagonal 400 px; 68 degrees diagonal -> f = 400 / tan(34 deg) = 593.02 px.
    assert focal_from_diagonal_fov(640, 480, math.radians(68)) == pytest.approx(593.0244, abs=1e-3)
    intr = Intrinsics.from_fov(214, 162, math.radians(68))
    assert intr.fx_px == intr.fy_px  # square pixels
    corner = np.array([213.0 - intr.cx_px, 161.0 - intr.cy_px]) / intr.fx_px
    # The frame's corner-to-corner span (pixel edges) is 68 degrees.
    half = math.atan(math.hypot(214, 162) / 2 / intr.fx_px)
    assert math.degrees(2 * half) == pytest.approx(68.0)
    assert np.linalg.norm(corner) < math.tan(half)


@settings(max_examples=30, deadline=None)
@given(
    cx=st.floats(-50, 50),
    cy=st.floats(-50, 50),
    r=st.floats(5, 500),
    start=st.floats(0, 2 * math.pi),
    span=st.floats(0.5, 2 * math.pi),
)
def test_circle_fit_is_exact_on_points_of_a_circle(cx, cy, r, start, span):
    a = np.linspace(start, start + span, 50)
    ex, ey, er = fit_circle(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))
    assert (ex, ey, er) == pytest.approx((cx, cy, r), rel=1e-6, abs=1e-6)


def test_image_centre_from_the_circular_field_of_view(pair640):
    true = pair640.intrinsics
    cx, cy, r = estimate_fov_circle(pair640.image1)
    assert math.hypot(cx - true.cx_px, cy - true.cy_px) < 0.5
    assert r == pytest.approx(true.fov_radius_px, abs=1.5)
    intr = intrinsics_from_fov_image(pair640.image1, math.radians(68))
    assert intr.fx_px == pytest.approx(true.fx_px)
    assert (intr.cx_px, intr.cy_px) == pytest.approx((true.cx_px, true.cy_px), abs=0.5)


def test_circle_centre_of_a_drawn_scope_image_off_centre():
    img = np.zeros((480, 640, 3), np.uint8)
    cv2.circle(img, (331, 236), 380, (60, 70, 200), -1, cv2.LINE_AA)
    cx, cy, _ = estimate_fov_circle(img)
    assert (cx, cy) == pytest.approx((331, 236), abs=0.5)


def test_no_visible_rim_falls_back_to_the_frame_centre():
    img = np.full((120, 160), 128, np.uint8)
    assert estimate_fov_circle(img) is None
    intr = intrinsics_from_fov_image(img, math.radians(68))
    assert (intr.cx_px, intr.cy_px) == (79.5, 59.5)


def test_intrinsics_json_round_trip_and_bad_files(tmp_path):
    intr = Intrinsics.from_fov(640, 480, math.radians(68), fov_radius_px=360.0)
    assert Intrinsics.from_json(intr.to_json()) == intr
    bad = tmp_path / "k.json"
    bad.write_text('{"K": [[1, 0], [0, 1]], "width": 3}')
    with pytest.raises(ReconstructionError, match="intrinsics"):
        Intrinsics.from_json(bad)
    with pytest.raises(ReconstructionError, match="cannot read"):
        Intrinsics.from_json(tmp_path / "missing.json")


def test_scaled_intrinsics_keep_the_field_of_view():
    intr = Intrinsics.from_fov(642, 486, math.radians(68))
    small = intr.scaled(1 / 3)
    assert small.size == (214, 162)
    assert small.fx_px == pytest.approx(intr.fx_px / 3)
    assert (small.cx_px, small.cy_px) == pytest.approx((106.5, 80.5))


REAL_FRAMES = ("astronaut", "coffee", "chelsea", "rocket")


def _photo(name: str) -> np.ndarray:
    skdata = pytest.importorskip("skimage.data")
    return getattr(skdata, name)()[..., ::-1].copy()


@pytest.mark.parametrize("name", REAL_FRAMES)
def test_a_rectangular_real_frame_has_no_circle_and_keeps_its_centre(name):
    """Photographs fill their frame: no black border, so no circle, whatever dark content they show; the
    report's calibration then keeps the frame's centre (the issue: a real endoscope frame had its centre
    moved by (-33, +23) px and 10-28 % of it masked)."""
    img = _photo(name)
    h, w = img.shape[:2]
    assert estimate_fov_circle(img) is None
    intr = intrinsics_from_fov_image(img, math.radians(68))
    assert (intr.cx_px, intr.cy_px) == ((w - 1) / 2, (h - 1) / 2) and intr.fov_radius_px is None


@pytest.mark.parametrize("name", REAL_FRAMES)
def test_the_same_frames_behind_a_circular_field_of_view_give_its_circle_or_none(name):
    """Masked by a black circle off the centre: the circle comes back within half a pixel, or, where dark
    content touches the border so that no fit explains it, not at all; never a wrong one."""
    img = _photo(name)
    h, w = img.shape[:2]
    cx, cy, r = w / 2 + 7.3, h / 2 - 4.1, 0.55 * min(w, h)
    yy, xx = np.mgrid[0:h, 0:w]
    img[(xx - cx) ** 2 + (yy - cy) ** 2 > r * r] = 0
    found = estimate_fov_circle(img)
    if name in ("chelsea", "rocket"):
        assert found is not None
    if found is not None:
        assert np.allclose(found, (cx, cy, r), atol=0.5)


def _tissue(w: int, h: int) -> np.ndarray:
    rng = np.random.default_rng(1)
    t = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 6)
    t = t / t.std()
    return np.clip(np.stack([90 + 25 * t, 100 + 25 * t, 190 + 30 * t], -1), 0, 255).astype(np.uint8)


def _behind_circle(img: np.ndarray, cx: float, cy: float, r: float) -> np.ndarray:
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    out = img.copy()
    out[(xx - cx) ** 2 + (yy - cy) ** 2 > r * r] = 0
    return out


@pytest.mark.parametrize("layout", ["text in the border", "hd tower", "grey frame line"])
def test_the_circle_of_usual_endoscope_layouts(layout):
    """A tower's text in the black border, a 16:9 HD picture that is mostly border, a capture card's thin
    grey line around the frame: the circle still comes back within half a pixel."""
    w, h, r = (1920, 1080, 530) if layout == "hd tower" else (1280, 1024, 480)
    cx, cy = w / 2 + 5, h / 2 - 3
    img = _behind_circle(_tissue(w, h), cx, cy, r)
    if layout == "text in the border":
        cv2.putText(img, "OLYMPUS 12:34:56", (20, 60), cv2.FONT_HERSHEY_SIMPLEX, 1.5, (255, 255, 255), 3)
        cv2.putText(img, "ZOOM x1.5  P:12", (860, 1000), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (255, 255, 255), 3)
    elif layout == "grey frame line":
        img[:2, :] = img[-2:, :] = 128
        img[:, :2] = img[:, -2:] = 128
    found = estimate_fov_circle(img)
    assert found is not None and np.allclose(found, (cx, cy, r), atol=0.5)
