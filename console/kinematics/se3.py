"""Rigid-body helpers on SE(3), vectorized over leading batch axes.

Conventions (written once, here):

- A twist is ``xi = (v, omega)``: linear part first, as in the report and viser. Modern Robotics orders it
  ``(omega, v)``; :func:`swap_twist_order` is the one place that converts between the two.
- Homogeneous transforms are ``(*batch, 4, 4)`` arrays ``[[R, p], [0, 1]]``.
- Quaternions are ``wxyz`` with ``w >= 0``.

References: Murray, Li, Sastry 1994 (the formulation used in Cavusoglu 1997, ch. 3): eq. (2.36) for the
exponential of a twist, (2.58) for the adjoint.
"""

from __future__ import annotations

import math

import numpy as np

#: Below this rotation angle (rad) the Rodrigues coefficients use their Taylor series; the series to the
#: terms kept is exact to machine precision there, while the closed form loses digits to cancellation.
SMALL_ANGLE_RAD = 1e-4


def _check(x: np.ndarray, tail: tuple[int, ...], what: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    assert x.shape[x.ndim - len(tail) :] == tail, f"{what}: shape should be (*, {', '.join(map(str, tail))})"
    return x


def hat(omega: np.ndarray) -> np.ndarray:
    """``(*, 3) -> (*, 3, 3)``: the skew matrix with ``hat(w) @ x == cross(w, x)``."""
    w = _check(omega, (3,), "hat")
    out = np.zeros((*w.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def vee(W: np.ndarray) -> np.ndarray:
    """``(*, 3, 3) -> (*, 3)``: inverse of :func:`hat` (reads the skew part)."""
    W = _check(W, (3, 3), "vee")
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], axis=-1
    )


def twist_hat(xi: np.ndarray) -> np.ndarray:
    """``(*, 6) -> (*, 4, 4)``: the se(3) matrix ``[[hat(omega), v], [0, 0]]`` of a twist ``(v, omega)``."""
    xi = _check(xi, (6,), "twist_hat")
    out = np.zeros((*xi.shape[:-1], 4, 4))
    out[..., :3, :3] = hat(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def twist_vee(Xi: np.ndarray) -> np.ndarray:
    """``(*, 4, 4) -> (*, 6)``: inverse of :func:`twist_hat`, twist order ``(v, omega)``."""
    Xi = _check(Xi, (4, 4), "twist_vee")
    return np.concatenate([Xi[..., :3, 3], vee(Xi[..., :3, :3])], axis=-1)


def swap_twist_order(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Convert between the report's twist order ``(v, omega)`` and Modern Robotics' ``(omega, v)``.

    The map swaps the two 3-blocks along ``axis`` and is its own inverse, so the same function converts
    both ways. For a ``6 x 6`` adjoint apply it along both axes; for a Jacobian along the row axis (-2).
    """
    x = np.asarray(x, dtype=float)
    assert x.shape[axis] == 6, "swap_twist_order: the twist axis should have length 6"
    return np.concatenate(np.split(x, 2, axis=axis)[::-1], axis=axis)


def _rodrigues_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sin(t)/t, (1-cos t)/t^2, (t - sin t)/t^3`` with their series near 0 (no division by zero)."""
    t2 = theta * theta
    small = theta < SMALL_ANGLE_RAD
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (safe - np.sin(safe)) / (safe**3))
    return a, b, c


def exp_so3(omega: np.ndarray) -> np.ndarray:
    """``(*, 3) -> (*, 3, 3)``: rotation ``exp(hat(omega))`` by Rodrigues' formula.

    References: Murray, Li, Sastry 1994, eq. (2.14).
    """
    w = _check(omega, (3,), "exp_so3")
    if w.shape == (3,):
        return _exp_so3_one(*w.tolist())
    a, b, _ = _rodrigues_coefficients(np.linalg.norm(w, axis=-1))
    W = hat(w)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def _exp_so3_one(x: float, y: float, z: float) -> np.ndarray:
    """:func:`exp_so3` of one rotation vector in floats (the loop calls it every tick)."""
    return np.array(exp_so3_rows(x, y, z))


def exp_so3_rows(x: float, y: float, z: float) -> tuple[tuple[float, float, float], ...]:
    """:func:`exp_so3` of one rotation vector, as three row tuples of floats (no array is built)."""
    theta = math.sqrt(x * x + y * y + z * z)
    t2 = theta * theta
    if theta < SMALL_ANGLE_RAD:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    xx, yy, zz = x * x, y * y, z * z  # hat(w)^2 = w w^T - |w|^2 I
    return (
        (1.0 + b * (-zz - yy), a * -z + b * (y * x), a * y + b * (z * x)),
        (a * z + b * (x * y), 1.0 + b * (-zz - xx), a * -x + b * (z * y)),
        (a * -y + b * (x * z), a * x + b * (y * z), 1.0 + b * (-yy - xx)),
    )


def exp_twist(xi: np.ndarray, theta: np.ndarray | float = 1.0) -> np.ndarray:
    """``(*, 6) -> (*, 4, 4)``: ``exp(hat(xi) * theta)`` for a twist ``xi = (v, omega)``, closed form.

    ``theta`` broadcasts against the batch axes of ``xi``. Valid for any twist (pure translations included):
    ``p = (I t + (1 - cos) W + (t - sin) W^2) v`` with the coefficients' series used near zero.

    References: Murray, Li, Sastry 1994, eq. (2.36); Cavusoglu 1997, eq. (3.3).
    """
    xi = _check(xi, (6,), "exp_twist")
    xi = xi * np.asarray(theta, dtype=float)[..., None]
    v, w = xi[..., :3], xi[..., 3:]
    a, b, c = _rodrigues_coefficients(np.linalg.norm(w, axis=-1))
    W = hat(w)
    W2 = W @ W
    out = np.zeros((*xi.shape[:-1], 4, 4))
    out[..., :3, :3] = np.eye(3) + a[..., None, None] * W + b[..., None, None] * W2
    V = np.eye(3) + b[..., None, None] * W + c[..., None, None] * W2
    out[..., :3, 3] = (V @ v[..., None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def inverse(T: np.ndarray) -> np.ndarray:
    """``(*, 4, 4) -> (*, 4, 4)``: ``T^-1 = [[R^T, -R^T p], [0, 1]]``."""
    T = _check(T, (4, 4), "inverse")
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def adjoint(T: np.ndarray) -> np.ndarray:
    """``(*, 4, 4) -> (*, 6, 6)``: ``Ad_T = [[R, hat(p) R], [0, R]]`` acting on twists ``(v, omega)``.

    Satisfies ``T exp(hat(xi)) T^-1 = exp(hat(Ad_T xi))``.

    References: Murray, Li, Sastry 1994, eq. (2.58).
    """
    T = _check(T, (4, 4), "adjoint")
    R = T[..., :3, :3]
    out = np.zeros((*T.shape[:-2], 6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., :3, 3:] = hat(T[..., :3, 3]) @ R
    return out


def product_of_exponentials(twists: np.ndarray, theta: np.ndarray, g0: np.ndarray) -> np.ndarray:
    """``g(theta) = exp(xi_1 theta_1) ... exp(xi_n theta_n) g(0)``: twists ``(n, 6)``, theta ``(*, n)``.

    The generic (slow) form, kept as the reference the hand-expanded kinematics are tested against.

    References: Cavusoglu 1997, eqs. (3.3), (3.13), (3.40).
    """
    twists = _check(twists, (6,), "product_of_exponentials twists")
    theta = np.asarray(theta, dtype=float)
    assert twists.ndim == 2 and theta.shape[-1] == twists.shape[0], "theta should be (*, n) for n twists"
    out = np.broadcast_to(np.eye(4), (*theta.shape[:-1], 4, 4))
    for i in range(twists.shape[0]):
        out = out @ exp_twist(twists[i], theta[..., i])
    return out @ _check(g0, (4, 4), "g0")


def matrix_to_quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """``(*, 3, 3) -> (*, 4)``: unit quaternion ``wxyz`` with ``w >= 0`` (Shepperd's method, stable)."""
    R = _check(R, (3, 3), "matrix_to_quaternion_wxyz")
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # Four candidate formulas, each well conditioned when its own pivot is the largest.
    cands = np.stack(
        [
            np.stack([1 + trace, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                      R[..., 1, 0] - R[..., 0, 1]], -1),
            np.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22, R[..., 0, 1] + R[..., 1, 0],
                      R[..., 0, 2] + R[..., 2, 0]], -1),
            np.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 - m00 + m11 - m22,
                      R[..., 1, 2] + R[..., 2, 1]], -1),
            np.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1],
                      1 - m00 - m11 + m22], -1),
        ],
        axis=-2,
    )  # fmt: skip
    pivots = np.stack([trace, m00, m11, m22], -1)
    best = np.argmax(pivots, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """``(*, 4) -> (*, 3, 3)``: rotation matrix of a quaternion ``wxyz`` (normalized first)."""
    q = _check(q, (4,), "quaternion_wxyz_to_matrix")
    if q.shape == (4,):
        # One quaternion (the loop, every tick): floats, not a dozen stacks of 0-d arrays.
        w, x, y, z = q.tolist()
        n = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n, x / n, y / n, z / n
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def pose_to_wxyz_xyz(T: np.ndarray) -> np.ndarray:
    """``(*, 4, 4) -> (*, 7)``: ``(w, x, y, z, px, py, pz)``, the layout viser's ``SE3`` uses."""
    T = _check(T, (4, 4), "pose_to_wxyz_xyz")
    return np.concatenate([matrix_to_quaternion_wxyz(T[..., :3, :3]), T[..., :3, 3]], axis=-1)


# One rotation in floats: the forms the 1 kHz loop and its kernels use (a numpy call on a 3x3 costs more than
# the arithmetic), beside the array forms above; the tests hold the two equal.


def log_so3_floats(r00, r01, r02, r10, r11, r12, r20, r21, r22) -> tuple[float, float, float]:
    """Rotation vector (axis times angle, angle in [0, pi]) of a rotation given row-major as nine floats."""
    cos = max(-1.0, min(1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    angle = math.acos(cos)
    if angle < 1e-6:
        return 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    if angle > math.pi - 1e-6:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part, the column of
        # R + I with the largest diagonal entry (the first of equals, as np.argmax).
        if r00 >= r11 and r00 >= r22:
            x, y, z = r00 + 1.0, r10, r20
        elif r11 >= r22:
            x, y, z = r01, r11 + 1.0, r21
        else:
            x, y, z = r02, r12, r22 + 1.0
        norm = math.sqrt(x * x + y * y + z * z)
        return angle * x / norm, angle * y / norm, angle * z / norm
    k = angle / (2.0 * math.sin(angle))
    return k * (r21 - r12), k * (r02 - r20), k * (r10 - r01)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a 3x3 rotation matrix (axis times angle, angle in [0, pi])."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"log_so3: shape should be (3, 3), got {R.shape}")
    return np.array(log_so3_floats(*R.ravel().tolist()))


def quat_wxyz(R) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of one 3x3 rotation: the scalar hot-path twin of
    :func:`console.kinematics.se3.matrix_to_quaternion_wxyz` (Shepperd's method, tested equal)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist() if hasattr(R, "tolist") else R
    return quat_floats(a, b, c, d, e, f, g, h, i)


def quat_floats(a, b, c, d, e, f, g, h, i) -> tuple[float, float, float, float]:
    """:func:`quat_wxyz` of the rotation with these entries, row by row (floats only: a compiled tick
    computes its quaternions with it)."""
    tr = a + e + i
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s)
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = ((h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s)
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = ((c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = ((d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def matrix_from_wxyz(q) -> np.ndarray:
    """3x3 rotation of a (not necessarily unit) quaternion (w, x, y, z): scalar twin of
    :func:`console.kinematics.se3.quaternion_wxyz_to_matrix` for the hot path (tested equal)."""
    w, x, y, z = (float(v) for v in q)
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n
    return np.array([
        [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
        [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
        [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
    ])  # fmt: skip
