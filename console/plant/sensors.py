"""Position sensors of the slave: Hall-effect angle sensors on the millirobot, encoders on the DC servos.

Section 4.1: "The quadratic position vs. angle characteristics (see figure 4.1) of the Hall effect sensors
used for position feedback from millirobot need to be compensated in the controller"; section 4.2: "The
sensor outputs are compensated for the nonlinear input-output characteristics." Figure 4.1 ("Yaw sensor
input-output characteristic") did not survive the scan, so its numbers are not known: the default
characteristic :data:`YAW_SENSOR` is a chosen quadratic, monotone over the wrist's +-45 deg, with about
10 % curvature across the range, the shape the text describes.

Sensor model: ``V = a0 + a1 theta + a2 theta^2`` (V), optional Gaussian noise and ADC quantization.
Compensation: fit ``(a0, a1, a2)`` to a few calibration points by least squares, then invert the quadratic
on its monotone branch, ``theta = (sigma sqrt(a1^2 + 4 a2 (V - a0)) - a1) / (2 a2)`` with ``sigma`` the sign
of the slope over the range, evaluated in whichever of its two algebraic forms avoids cancellation (the
other, ``2 (V - a0) / (a1 + sigma sqrt(...))``, also holds for ``a2 -> 0``).

Encoders: a count is ``floor(theta / resolution)``; the angle read back is the count times the resolution.

Noise is drawn from an explicit ``numpy.random.Generator`` passed by the caller; without one, no noise.

References: Cavusoglu (1997) sections 4.1-4.2, figure 4.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HallCharacteristic:
    """``V = a0 + a1 theta + a2 theta^2`` over ``[angle_min_rad, angle_max_rad]`` (monotone there)."""

    a0_v: float
    a1_v_per_rad: float
    a2_v_per_rad2: float
    angle_min_rad: float = -math.pi / 4
    angle_max_rad: float = math.pi / 4

    def __post_init__(self) -> None:
        slopes = [
            self.a1_v_per_rad + 2 * self.a2_v_per_rad2 * t for t in (self.angle_min_rad, self.angle_max_rad)
        ]
        if min(slopes) * max(slopes) <= 0 or self.angle_min_rad >= self.angle_max_rad:
            raise ValueError(f"characteristic is not monotone over the range: slopes {slopes}")


@dataclass(frozen=True)
class HallSensorParams:
    characteristic: HallCharacteristic
    #: Standard deviation of the output noise (only with a generator).
    noise_std_v: float = 2e-3
    #: ADC step (12 bits over 5 V); 0 disables quantization.
    adc_step_v: float = 5.0 / 4096


#: Chosen stand-in for figure 4.1: 2.5 V at straight, 1.6 V/rad, 0.35 V/rad^2 (slope 1.05-2.15 V/rad).
YAW_SENSOR = HallCharacteristic(2.5, 1.6, 0.35)


def hall_voltage(
    params: HallSensorParams, angle_rad: np.ndarray, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Sensor output for ``angle_rad``: the quadratic, plus noise if ``rng`` is given, then the ADC."""
    c = params.characteristic
    t = np.asarray(angle_rad, dtype=float)
    v = c.a0_v + c.a1_v_per_rad * t + c.a2_v_per_rad2 * t**2
    if rng is not None and params.noise_std_v > 0:
        v = v + rng.normal(0.0, params.noise_std_v, size=v.shape)
    if params.adc_step_v > 0:
        v = np.round(v / params.adc_step_v) * params.adc_step_v
    return v


def fit_hall(
    angle_rad: np.ndarray,
    voltage_v: np.ndarray,
    angle_min_rad: float | None = None,
    angle_max_rad: float | None = None,
) -> HallCharacteristic:
    """Least-squares quadratic through calibration points (at least 3), valid over their span by default."""
    t = np.asarray(angle_rad, dtype=float).ravel()
    v = np.asarray(voltage_v, dtype=float).ravel()
    if t.size < 3 or t.size != v.size:
        raise ValueError(f"need >= 3 paired calibration points, got {t.size} angles and {v.size} voltages")
    design = np.stack([np.ones_like(t), t, t**2], axis=-1)
    (a0, a1, a2), *_ = np.linalg.lstsq(design, v, rcond=None)
    lo = float(t.min()) if angle_min_rad is None else angle_min_rad
    hi = float(t.max()) if angle_max_rad is None else angle_max_rad
    return HallCharacteristic(float(a0), float(a1), float(a2), lo, hi)


def hall_angle(characteristic: HallCharacteristic, voltage_v: np.ndarray) -> np.ndarray:
    """Compensation: the inverse of the quadratic on its monotone branch, clamped to the calibrated range."""
    c = characteristic
    dv = np.asarray(voltage_v, dtype=float) - c.a0_v
    disc = np.maximum(c.a1_v_per_rad**2 + 4.0 * c.a2_v_per_rad2 * dv, 0.0)
    # The branch whose slope a1 + 2 a2 theta = +-sqrt(disc) has the sign of the slope over the range.
    mid = 0.5 * (c.angle_min_rad + c.angle_max_rad)
    sigma = 1.0 if c.a1_v_per_rad + 2.0 * c.a2_v_per_rad2 * mid > 0 else -1.0
    root = sigma * np.sqrt(disc)
    if c.a1_v_per_rad * sigma > 0:  # a1 and root agree in sign: no cancellation in a1 + root
        with np.errstate(divide="ignore", invalid="ignore"):
            t = 2.0 * dv / (c.a1_v_per_rad + root)
    else:  # the branch away from theta = 0: -a1 and root agree in sign (a2 != 0 here)
        t = (root - c.a1_v_per_rad) / (2.0 * c.a2_v_per_rad2)
    return np.clip(t, c.angle_min_rad, c.angle_max_rad)


def encoder_counts(angle_rad: np.ndarray, counts_per_rev: int) -> np.ndarray:
    """Integer count of an incremental encoder (zeroed at angle 0): ``floor(theta / (2 pi / cpr))``."""
    return np.floor(np.asarray(angle_rad, dtype=float) / (2 * math.pi) * counts_per_rev).astype(np.int64)


def encoder_angle(angle_rad: np.ndarray, counts_per_rev: int) -> np.ndarray:
    """The angle the controller reads from the encoder: the count times the resolution."""
    return encoder_counts(angle_rad, counts_per_rev) * (2 * math.pi / counts_per_rev)
